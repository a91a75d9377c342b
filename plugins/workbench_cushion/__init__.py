"""`cushion`: a physically-motivated score of what the bead cushion can reach (rolling ball, indentation depth,
slip-off angle) and seal (contact plus enclosed pockets over the porous area), ridge-fitted. See docs/cushion.md."""

from workbench.hookspecs import hookimpl

from .method import Cushion

__all__ = ["Cushion"]


@hookimpl
def workbench_register_methods(register):
    register(Cushion)
