"""Parametric shape generators for the paper's training objects (Appendix A) and validation families (section
3.3), registered through the `workbench_register_shapes` hook: `register(name, generator)` with
generator(**params) -> trimesh.Trimesh in mm. A user's plugin adds shape families the same way."""

from workbench.hookspecs import hookimpl

from .generators import GENERATORS


@hookimpl
def workbench_register_shapes(register):
    for name, generator in GENERATORS.items():
        register(name, generator)
