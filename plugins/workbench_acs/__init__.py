"""Analytical contact score (paper 3.1.3-3.1.4): the contact fraction S_a_extended of a part's height grid (Eq. 3)
and its calibrated fit to C_combined (Eq. 4-6), found by a grid search over the grid and segmentation settings and
the cut-off diameter. See docs/methods.md for the choices the paper leaves open."""

from workbench.hookspecs import hookimpl

from .method import Acs

__all__ = ["Acs"]


@hookimpl
def workbench_register_methods(register):
    register(Acs)
