"""Hook specifications: the only way methods, formats, shapes, grid builders and commands reach the core.

Each hook receives a `register` callback (as in simonw/llm); a plugin calls it once per thing it adds.
"""

import pluggy

hookspec = pluggy.HookspecMarker("workbench")
hookimpl = pluggy.HookimplMarker("workbench")


@hookspec
def workbench_register_methods(register):
    """Register prediction methods: `register(MethodClass)`, a class with `name`, `fit` and `predict`."""


@hookspec
def workbench_register_formats(register):
    """Register geometry readers: `register(extension, reader)`, reader(path) -> Geometry."""


@hookspec
def workbench_register_shapes(register):
    """Register parametric shape generators: `register(name, generator)`, generator(**params) -> trimesh.Trimesh."""


@hookspec
def workbench_register_grid_builders(register):
    """Register height-grid builders: `register(name, builder)`, builder(geometry, params) -> HeightGrid."""


@hookspec
def workbench_register_commands(cli):
    """Add commands to the `workbench` CLI: `cli` is the root click group."""
