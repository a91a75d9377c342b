"""`cushion`: what a bead cushion behind a membrane can reach (a rolling ball of radius rho, sinking at most delta,
slipping off faces steeper than a friction angle) and seal (contact plus enclosed pockets, counted where they
overlap the porous area; an open channel leaks), as a ridge regression of C_combined on three features of it.
Settings searched on a small grid fixed by physical reasoning, ranked by PRESS inside `fit` (as acs-plus)."""

from __future__ import annotations

import datetime as _dt

import numpy as np

from workbench import cache
from workbench.cache import grid_memo
from workbench.errors import MethodError
from workbench.grid import GridParams
from workbench.methods import Method
from workbench_acs_plus import regress

from . import reach, table

# Fixed before anything was measured (docs/cushion.md gives the reasons).
DEFAULT_SPACE = {
    "rho_mm": [3.0, 6.0, 12.0, 24.0],  # bead radius, bead diameter, 2 and 4 beads: the membrane's bending radius
    "depth_mm": [15.0, 30.0, 45.0],  # a quarter to three quarters of the 60 mm cushion height
    "tol_mm": [0.5, 2.0],  # below the 1.25 mm membrane / about one cell's rise at 45 deg on the 2 mm grid
    "slope_max_deg": [35.0, 50.0, 90.0],  # friction angle of PU on PLA (mu 0.7, 1.2); 90: no slip-off limit
    "ridge": [0.0, 0.001, 0.01],  # as acs-plus
}
FAST_SPACE = {
    "rho_mm": [6.0, 12.0],
    "depth_mm": [30.0, 45.0],
    "tol_mm": [2.0],
    "slope_max_deg": [50.0, 90.0],
    "ridge": [0.001],
}
KEYS = ("rho_mm", "depth_mm", "tol_mm", "slope_max_deg")


class Cushion(Method):
    name = "cushion"
    order = 20  # beyond the paper
    description = ("cushion reach (rolling ball of radius rho, indentation depth, slip-off angle) and seal "
                   "(contact + enclosed pockets over the porous area), ridge-fitted, settings ranked by PRESS")
    needs_training = True
    stores_state = True

    @classmethod
    def default_params(cls) -> dict:
        return {
            "features": ["seal", "leak_porous", "contact_rim"],
            **{k: list(v) for k, v in DEFAULT_SPACE.items()},
            "d_grid_mm": 2.0,  # 3 cells per 6 mm bead: finer detail than a bead the membrane cannot follow
            "z_stat": 0.5,
            "diameter_mm": 0.0,  # 0: the gripper's diameter
            "porous_diameter_mm": 0.0,  # 0: the gripper's porous diameter
            "average_top": 10,  # predict with the mean of the best this many candidates (as acs-plus)
            "clip_to_training": True,  # answer within [min, max] of the training C (as acs-plus)
            "builder": "raster",
            # the cells that block air: "tol" the contact cells (shipped); a number in mm: only cells touched
            # within it (tried once after the first leave-one-out figure, worse: docs/cushion.md)
            "seal_gap_mm": "tol",
        }

    @classmethod
    def fast_params(cls) -> dict:
        return {k: list(v) for k, v in FAST_SPACE.items()}

    # ------------------------------------------------------------------------------------------------ settings
    def _feature_names(self) -> list[str]:
        names = [str(f) for f in self.params["features"]]
        if not names or any(f not in reach.FEATURES for f in names):
            raise MethodError(f"{self.name}: features must be some of {', '.join(reach.FEATURES)}")
        return names

    def space(self, gripper) -> table.Space:
        p = self.params
        try:
            return table.Space(tuple(p["rho_mm"]), tuple(p["depth_mm"]), tuple(p["tol_mm"]),
                               tuple(p["slope_max_deg"]), float(p["d_grid_mm"]), float(p["z_stat"]),
                               float(p["diameter_mm"] or gripper.diameter_mm),
                               float(p["porous_diameter_mm"] or gripper.porous_diameter_mm), str(p["builder"]),
                               p["seal_gap_mm"])
        except ValueError as exc:
            raise MethodError(f"{self.name}: {exc}") from None

    def grid_params(self, gripper, state) -> GridParams:
        s = state or {}
        return GridParams(d_grid_mm=float(s.get("d_grid_mm", self.params["d_grid_mm"])),
                          z_stat=float(s.get("z_stat", self.params["z_stat"])),
                          builder=str(s.get("builder", self.params["builder"])))

    # ------------------------------------------------------------------------------------------------ fit
    def fit(self, training, gripper, progress=None) -> dict:
        if len(training) < 4:
            raise MethodError(f"{self.name}: needs at least 4 training objects (got {len(training)})")
        names = self._feature_names()
        space = self.space(gripper)
        T = table.training_table(training, space, progress)  # (n, rho, depth, tol, slope, FEATURES)
        idx = [reach.FEATURES.index(f) for f in names]
        n = T.shape[0]
        Xb = T[..., idx].reshape(n, -1, len(names)).transpose(1, 0, 2)  # (candidates, n, k)
        n_b = Xb.shape[0]
        C = np.array([o.c_combined for o in training], float)
        lams = [float(v) for v in self.params["ridge"]]
        if not lams:
            raise MethodError(f"{self.name}: ridge must list at least one lambda")
        fits = regress.ridge_press_each(Xb, C, lams)  # the centring and Gram matrices made once for every lambda
        coefs = np.stack([coef for coef, _, _ in fits])  # (n_lambda, B, ...)
        presses = np.stack([press for _, press, _ in fits])
        order = np.argsort(presses.ravel(), kind="stable")  # ties: the first in the search order
        newtons_per_c = gripper.force_n(1.0)
        members = []
        for flat in order[: max(1, int(self.params["average_top"]))]:
            il, ib = divmod(int(flat), n_b)
            cand = np.unravel_index(ib, space.shape)
            members.append({**{k: float(getattr(space, k)[i]) for k, i in zip(KEYS, cand)}, "ridge": lams[il],
                            "coefficients": [float(c) for c in coefs[il, ib]],
                            "press_rmse_n": float(presses[il, ib]) * newtons_per_c, "_b": ib})
        lo, hi = (float(C.min()), float(C.max())) if self.params["clip_to_training"] else (0.0, 1.0)
        fitted = np.mean([[regress.predict_c(Xb[m["_b"], j], m["coefficients"], lo, hi) for j in range(n)]
                          for m in members], axis=0)
        x_best = T[(slice(None),) + np.unravel_index(members[0]["_b"], space.shape)]
        for m in members:
            del m["_b"]
        return {
            "features": names,
            **{k: v for k, v in members[0].items() if k != "press_rmse_n"},  # the best member, for display
            "members": members,  # predict answers the mean of the members' clipped predictions
            "d_grid_mm": space.d_grid_mm, "z_stat": space.z_stat, "builder": space.builder,
            "diameter_mm": space.diameter_mm, "porous_diameter_mm": space.porous_diameter_mm,
            "seal_gap_mm": space.seal_gap_mm,
            "c_range": [lo, hi],
            "press_rmse_n": members[0]["press_rmse_n"],  # leave-one-out inside training, best member
            "rmse_n": float(np.sqrt(((fitted - C) ** 2).mean())) * newtons_per_c,  # in-sample, the average
            "n_objects": n,
            "training_fingerprint": training.fingerprint() if hasattr(training, "fingerprint") else "",
            "calibrated_at": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "report": {"n_candidates": int(n_b) * len(lams), "search_space": space.to_dict(),
                       "n_combinations": int(n_b) * len(lams), "n_diameters": 1,  # for `workbench calibrate`
                       "objects": [{"name": o.name, "measured_c": float(o.c_combined), "fitted_c": float(fitted[j]),
                                    "features": dict(zip(reach.FEATURES, map(float, x_best[j])))}
                                   for j, o in enumerate(training)]},
        }

    # ------------------------------------------------------------------------------------------------ predict
    @staticmethod
    def members(state) -> list[dict]:
        return state.get("members") or [{k: state[k] for k in (*KEYS, "coefficients") if k in state}]

    def member_features(self, grid, state) -> list[dict] | None:
        """Every member's features (all of reach.FEATURES), one closing per distinct rho; None: no surface.
        Remembered per grid (`grid_memo`): leave-one-out asks the same part again with the members of each fold,
        and the closing is most of a prediction."""
        members = self.members(state)
        disc_args = (float(state["diameter_mm"]), float(state["porous_diameter_mm"]),
                     2 * max(float(m["rho_mm"]) for m in members))
        memo = grid_memo(grid, "cushion")
        if disc_args not in memo:
            memo[disc_args] = reach.prepare(grid, *disc_args)
        disc = memo[disc_args]
        if not np.isfinite(disc.top_mm):
            return None
        out = []
        seal_gap = state.get("seal_gap_mm", "tol")
        for m in members:
            rho = float(m["rho_mm"])
            if (disc_args, rho) not in memo:
                memo[disc_args, rho] = _envelope(grid, disc, disc_args, rho)
            key = (disc_args, rho, float(m["depth_mm"]), float(m["tol_mm"]), float(m["slope_max_deg"]), seal_gap)
            if key not in memo:
                memo[key] = reach.candidate_features(disc, memo[disc_args, rho], *key[2:])
            out.append(dict(memo[key]))
        return out

    def predict(self, grid, gripper, state, dp_bar=None):
        if not state or "coefficients" not in state:
            raise MethodError(f"{self.name}: no calibration (run `workbench calibrate --method {self.name}`)")
        members = self.members(state)
        values = self.member_features(grid, state)
        settings = {k: state[k] for k in (*KEYS, "d_grid_mm") if k in state}
        if values is None:  # no surface under the disc: nothing to hold
            return self.answer(0.0, gripper, dp_bar, {"features": list(state["features"]), "no_surface": True,
                                                      **settings})
        lo, hi = state.get("c_range", [0.0, 1.0])
        cs = [regress.predict_c([v[f] for f in state["features"]], m["coefficients"], lo, hi)
              for v, m in zip(values, members)]
        details = {**values[0], "features": list(state["features"]), "coefficients": list(state["coefficients"]),
                   "n_members": len(members), "c_members": cs, **settings}
        return self.answer(float(np.mean(cs)), gripper, dp_bar, details)


def _envelope(grid, disc, disc_args: tuple, rho_mm: float):
    """`reach.envelope_mm` of a whole part's grid, kept in the workspace's array cache under what the grid holds
    (its part and grid parameters): the closing is most of a prediction, and a part read again (a new app, a
    command run again) is a new grid object to `grid_memo`. Any other grid (a cut, a placement window) is closed
    anew."""
    def build():
        return reach.envelope_mm(disc.surface_mm, rho_mm, disc.d_grid_mm)

    source, params = grid.meta.get("source_hash"), grid.meta.get("params")
    if not source or not params or grid.inside is not None:
        return build()
    key = cache.array_key(source, params, grid.d_grid_mm, *disc_args, rho_mm)
    return cache.get_or_build("cushion-envelope", key, build,
                              check=lambda env: env.shape == disc.surface_mm.shape)
