"""Extensions of the analytical contact score (paper 4.3-4.5): enclosed pockets, porous-area vs rim weighting and
graded borders, as the methods acs-pockets, acs-weighted, acs-graded and acs-plus (all three). See docs/methods.md."""

from workbench.hookspecs import hookimpl

from .method import METHODS, AcsGraded, AcsPlus, AcsPockets, AcsWeighted

__all__ = ["AcsGraded", "AcsPlus", "AcsPockets", "AcsWeighted"]


@hookimpl
def workbench_register_methods(register):
    for m in METHODS:
        register(m)
