"""The permeability pre-filter (paper Eq. 2, sections 2.2, 3.3.1 and 4.6), with holes told from the margin.

S_a_permeability = n_perm / n_total at the gripper diameter and at the porous-area diameter. The open cells are
split (workbench.openings) into holes through the part and the uncovered margin where the part ends. A part is
predicted not graspable when more than `max_porous_permeability` (default 0.10) of the porous area is uncovered
margin (the gripper needs over ~90 % of its porous membrane covered, 2.2; the porous diameter is the one that
tells, 3.3.1, 4.6), or when holes above the grid's noise floor lie under the porous area (a leak straight into
the suction, 3.1 and 3.3.1). It only classifies: `c_combined` is None. Its `mask_holes` and `mask_margin` are
the TUI's permeability layers.
"""

from __future__ import annotations

from workbench import leak, openings
from workbench.hookspecs import hookimpl
from workbench.methods import Method


class Permeability(Method):
    name = "permeability"
    order = 0  # a pre-filter
    description = "Air-permeability pre-filter: holes and uncovered margin under the porous area (Eq. 2)"

    @classmethod
    def default_params(cls) -> dict:
        return {"max_porous_permeability": 0.10}

    def predict(self, grid, gripper, state=None, dp_bar=None):
        s_full = grid.s_a_permeability(gripper.diameter_mm)  # Eq. 2 at the gripper diameter
        s_porous = grid.s_a_permeability(gripper.porous_diameter_mm)  # Eq. 2 at the porous-area diameter
        limit = self.params["max_porous_permeability"]
        found = openings.measure(grid, gripper)
        _, holes, margin = openings.masks(grid, gripper)
        margin_porous = max(0.0, s_porous - found["grid_holes_fraction_porous"])
        holed = found["n_holes"] > 0 and not leak.has_pump(gripper)  # with a pump, the leak model tells
        details = {"s_a_permeability": s_full, "s_a_permeability_porous": s_porous,
                   "margin_fraction_porous": margin_porous, "max_porous_permeability": limit,
                   "openings": found, "mask_holes": holes, "mask_margin": margin,
                   "summary": f"open: {s_porous:.0%} of porous area, {s_full:.0%} of disc; "
                              + openings.summary(found)}
        if found["n_holes"] and leak.has_pump(gripper):
            details["dp_reached_bar"] = leak.reached_dp_bar(found["porous"]["holes_mm2"], gripper,
                                                            gripper.check_dp(dp_bar))
        return self.answer(None, gripper, dp_bar, details, graspable=bool(margin_porous <= limit and not holed))


@hookimpl
def workbench_register_methods(register):
    register(Permeability)
