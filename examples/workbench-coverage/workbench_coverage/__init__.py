"""An example third-party method: C_combined = k * (the share of the gripper disc the part covers), k fitted by
least squares on the training objects. Far too simple to predict well; it shows every part of the contract."""

import workbench
from workbench.methods import SUMMARY


class Coverage(workbench.Method):
    name = "coverage"
    description = "C proportional to the covered share of the disc (example plugin)"
    needs_training = True  # predict needs k from fit
    order = 60  # after the built-in methods in listings

    @classmethod
    def default_params(cls) -> dict:
        return {"diameter": "disc"}  # "disc": the whole gripper disc; "porous": the porous area only

    @classmethod
    def fast_params(cls) -> dict:
        return {}  # fitting is instant already

    def _covered(self, grid, gripper) -> float:
        d = gripper.diameter_mm if self.params["diameter"] == "disc" else gripper.porous_diameter_mm
        return 1.0 - grid.s_a_permeability(d)

    def fit(self, training, gripper, progress=None) -> dict:
        x = [self._covered(obj.grid(self.grid_params(gripper, None)), gripper) for obj in training]
        sxx = sum(v * v for v in x)
        k = sum(v * obj.c_combined for v, obj in zip(x, training)) / sxx if sxx else 0.0
        return {"k": k, "n": len(training)}

    def predict(self, grid, gripper, state, dp_bar=None):
        covered = self._covered(grid, gripper)
        return self.answer(state["k"] * covered, gripper, dp_bar,
                           {"covered": covered, SUMMARY: f"covers {covered:.0%} of the disc"})


@workbench.hookimpl
def workbench_register_methods(register):
    register(Coverage)
