"""Parametric shape generators for the paper's training objects (Appendix A) and validation families (section
3.3), registered through the `workbench_register_shapes` hook: `register(name, generator)` with
generator(**params) -> trimesh.Trimesh in mm. A user's plugin adds shape families the same way.

Registration is lazy: every `workbench` command loads the plugins, and trimesh (with manifold3d) is imported only
when a shape is actually generated.
"""

from workbench.hookspecs import hookimpl

# the names of workbench_shapes.generators.GENERATORS (a test keeps the two in step)
NAMES = ("plate", "disc", "cuboid", "tetrahedron", "corrugated", "beads", "cylinder", "edge", "orb", "cone",
         "pyramid", "perforated_plate", "step", "egg_crate")


def _lazy(name: str):
    def generator(**params):
        from .generators import GENERATORS

        return GENERATORS[name](**params)

    generator.__name__ = generator.__qualname__ = name
    generator.__doc__ = f"Shape generator {name!r} (see workbench_shapes.generators.{name})."
    return generator


@hookimpl
def workbench_register_shapes(register):
    for name in NAMES:
        register(name, _lazy(name))
