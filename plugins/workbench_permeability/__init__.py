"""The permeability pre-filter (paper Eq. 2, sections 2.2, 3.3.1 and 4.6).

S_a_permeability = n_perm / n_total at the gripper diameter and at the porous-area diameter. A part is predicted
not graspable when more than `max_porous_permeability` (default 0.10) of the porous area is open: the gripper
needs over ~90 % of its porous membrane covered to build a vacuum (2.2), and the paper found the porous diameter,
not the full one, to be the one that tells (3.3.1, 4.6). It only classifies: `c_combined` is None.
"""

from __future__ import annotations

from workbench.hookspecs import hookimpl
from workbench.methods import Method


class Permeability(Method):
    name = "permeability"
    order = 0  # a pre-filter
    description = "Air-permeability pre-filter: open fraction of the porous area (Eq. 2)"

    @classmethod
    def default_params(cls) -> dict:
        return {"max_porous_permeability": 0.10}

    def predict(self, grid, gripper, state=None, dp_bar=None):
        s_full = grid.s_a_permeability(gripper.diameter_mm)  # Eq. 2 at the gripper diameter
        s_porous = grid.s_a_permeability(gripper.porous_diameter_mm)  # Eq. 2 at the porous-area diameter
        limit = self.params["max_porous_permeability"]
        details = {"s_a_permeability": s_full, "s_a_permeability_porous": s_porous,
                   "max_porous_permeability": limit,
                   "summary": f"open: {s_porous:.0%} of porous area, {s_full:.0%} of disc"}
        return self.answer(None, gripper, dp_bar, details, graspable=bool(s_porous <= limit))


@hookimpl
def workbench_register_methods(register):
    register(Permeability)
