"""The analytical contact score as a workbench method: `fit` is the calibration grid search of paper 3.1.4,
`predict` computes S_a_extended (Eq. 3) at the calibrated settings and C_combined from the calibrated fit."""

from __future__ import annotations

import datetime as _dt

import numpy as np

from workbench import lazy
from workbench.cache import grid_memo
from workbench.errors import MethodError
from workbench.grid import GridParams
from workbench.methods import Method, Prediction

from . import contact, fits, positions, table

ndimage = lazy.module("scipy.ndimage")  # imported on first use: every command loads this plugin

# The documented default search space (docs/methods.md): 3 x 3 x 10 x 8 = 720 combinations, each with every
# cut-off diameter from 50 mm to the gripper's diameter in 0.1 mm steps (1001 for the 150 mm gripper).
DEFAULT_SPACE = {
    "d_grid_mm": [1.0, 1.5, 2.0],
    "z_stat": [0.1, 0.2, 0.5],
    "z_grasp_mm": [1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0],
    "z_comb_mm": [0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0],
}
# `--fast`: 2 x 1 x 5 x 4 = 40 combinations, the same diameters.
FAST_SPACE = {
    "d_grid_mm": [1.0, 2.0],
    "z_stat": [0.2],
    "z_grasp_mm": [2.0, 3.0, 5.0, 8.0, 12.0],
    "z_comb_mm": [0.0, 2.0, 5.0, 10.0],
}


_GROUPINGS: list = []  # (space key, geometry hashes, grouping) of the tables searched last (fits.distinct_columns)


def _grouping(training, space, S):
    """The distinct columns of S, from the grouping of a table over a superset of these objects when one was
    found before (a leave-one-out fold and its interval folds are subsets of the set fitted first): finding them
    costs a third of the search they save."""
    key = (space.segmentation_key(), tuple(space.grid_settings), space.builder)
    hashes = {o.geometry_hash for o in training}
    for k, have, grouping in _GROUPINGS:
        if k == key and hashes <= have:
            return grouping
    grouping = fits.distinct_columns(S.reshape(S.shape[0], -1)) or ()
    _GROUPINGS.insert(0, (key, hashes, grouping))
    del _GROUPINGS[4:]
    return grouping


def _fitted(S, i, res) -> float:
    return float(fits.predict_c(S[i, res["combo"], res["diameter_index"]], res["coefficients"]))


class Acs(Method):
    name = "acs"
    order = 10  # the paper's first method
    description = "Analytical contact score: contact fraction S_a_extended (Eq. 3) with a calibrated fit (Eq. 4-6)"
    needs_training = True
    stores_state = True

    @classmethod
    def default_params(cls) -> dict:
        return {
            "fit": "linear",  # the paper's choice (3.1.4): the quadratic fit does not improve the RMSE
            **{k: list(v) for k, v in DEFAULT_SPACE.items()},
            "diameter_min_mm": 50.0,
            "diameter_max_mm": 0.0,  # 0: the gripper's diameter
            "diameter_step_mm": 0.1,
            "connectivity": 8,
            "combine": "top",
            "builder": "raster",
            "segment_region": "disc",
            "workers": 0,  # 0: every core
        }

    @classmethod
    def fast_params(cls) -> dict:
        """The smaller search space `--fast` uses (calibrate and leave-one-out validation)."""
        return {k: list(v) for k, v in FAST_SPACE.items()}

    # ------------------------------------------------------------------------------------------------ settings
    def space(self, gripper) -> table.SearchSpace:
        p = self.params
        if p["fit"] not in fits.FITS:
            raise MethodError(f"acs: fit must be one of {', '.join(fits.FITS)}, not {p['fit']!r}")
        d_max = float(p["diameter_max_mm"] or gripper.diameter_mm)
        try:
            return table.SearchSpace(tuple(p["d_grid_mm"]), tuple(p["z_stat"]), tuple(p["z_grasp_mm"]),
                                     tuple(p["z_comb_mm"]), float(p["diameter_min_mm"]), d_max,
                                     float(p["diameter_step_mm"]), int(p["connectivity"]), str(p["combine"]),
                                     str(p["builder"]), str(p["segment_region"]))
        except ValueError as exc:
            raise MethodError(f"acs: {exc}") from None

    def grid_params(self, gripper, state) -> GridParams:
        if not state:
            return GridParams(d_grid_mm=1.0, z_stat=0.2, builder=self.params["builder"])
        return GridParams(d_grid_mm=float(state["d_grid_mm"]), z_stat=float(state["z_stat"]),
                          builder=str(state.get("builder", "raster")))

    # ------------------------------------------------------------------------------------------------ fit
    def fit(self, training, gripper, progress=None) -> dict:
        """The calibration grid search (3.1.4) on the training set: the best parameters of each fit by RMSE in N.
        The state's top level is the fit named by the `fit` setting; `report` holds the curves and fitted values."""
        if len(training) < 2:
            raise MethodError(f"acs: calibration needs at least 2 training objects with measured C_combined "
                              f"(got {len(training)})")
        space = self.space(gripper)
        workers = int(self.params["workers"]) or None
        S = table.training_table(training, space, progress, workers)
        C = np.array([o.c_combined for o in training], float)
        newtons_per_c = gripper.force_n(1.0)  # RMSE in N: C x dp_max x A_tmax
        found = fits.search(S, C, newtons_per_c, progress=progress, distinct=_grouping(training, space, S))
        diameters = space.diameters_mm
        chosen = self.params["fit"]
        per_fit = {}
        for f, res in found.items():
            combo = space.combo(res["combo"])
            per_fit[f] = {**combo, "diameter_mm": float(diameters[res["diameter_index"]]),
                          "coefficients": res["coefficients"], "rmse_n": res["best_rmse_n"]}
        report = {
            "diameter_mm": diameters.tolist(),
            # Fig. 13a: the best RMSE over every combination, per diameter and fit
            "best_rmse_by_diameter_n": {f: res["rmse_n"].min(axis=0).tolist() for f, res in found.items()},
            "objects": [
                {"name": o.name, "category": o.category, "measured_c": float(o.c_combined),
                 "s_a_extended": float(S[i, found[chosen]["combo"], found[chosen]["diameter_index"]]),
                 "fitted_c": _fitted(S, i, found[chosen]),
                 "by_fit": {f: {"s_a_extended": float(S[i, r["combo"], r["diameter_index"]]),
                                "fitted_c": _fitted(S, i, r)} for f, r in found.items()}}
                for i, o in enumerate(training)],
            "best": {f: [r["diameter_mm"], r["rmse_n"]] for f, r in per_fit.items()},
            "fit": chosen,
            "n_combinations": space.n_combos,
            "n_diameters": len(diameters),
            "search_space": space.to_dict(),
        }
        best = per_fit[chosen]
        return {
            "fit": chosen,
            **best,
            "connectivity": space.connectivity,
            "combine": space.combine,
            "builder": space.builder,
            "segment_region": space.segment_region,
            "region_diameter_mm": space.diameter_max_mm,
            "n_objects": len(training),
            "training": training.name if hasattr(training, "name") else "",
            "training_fingerprint": training.fingerprint() if hasattr(training, "fingerprint") else "",
            "calibrated_at": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "fits": per_fit,
            "report": report,
        }

    # ------------------------------------------------------------------------------------------------ predict
    def predict(self, grid, gripper, state, dp_bar=None):
        if not state or "coefficients" not in state:
            raise MethodError("acs: no calibration (run `workbench calibrate --method acs`)")
        zg, zc, d = float(state["z_grasp_mm"]), float(state["z_comb_mm"]), float(state["diameter_mm"])
        region = float(state.get("region_diameter_mm", gripper.diameter_mm))
        connectivity = int(state.get("connectivity", 8))
        combine = str(state.get("combine", "top"))
        seg_region = str(state.get("segment_region", "disc"))
        # S_a_extended of these settings stays with the grid: validate's folds mostly calibrate the same ones
        memo = grid_memo(grid, "acs")
        key = (zg, zc, d, region, seg_region, connectivity, combine)
        if key not in memo:
            prep = contact.prepare(grid, np.array([d]), region, seg_region, keep=True)
            memo[key] = (float(contact.s_a_extended_table(prep, [zg], [zc], connectivity, combine)[0, 0, 0]),
                         int(prep.total_by_diameter[0]))
        s, n_total = memo[key]
        c = float(fits.predict_c(s, state["coefficients"]))
        details = {"s_a_extended": s, "n_total": n_total, "fit": state.get("fit", "linear"),
                   "d_grid_mm": grid.d_grid_mm, "z_stat": float(state["z_stat"]), "z_grasp_mm": zg,
                   "z_comb_mm": zc, "diameter_mm": d, "coefficients": list(state["coefficients"])}
        return self.answer(c, gripper, dp_bar, details)

    # ------------------------------------------------------------------------------------------------ placement
    def predict_positions(self, grid, gripper, state, centres_mm, dp_bar=None):
        """Placement: the same answers as `predict(grid.cut(gripper.diameter_mm, centre))` at each centre, with the
        roughness computed once for the whole grid (`positions.Windows`) and only steps V-VII per position."""
        if not state or "coefficients" not in state or grid.inside is not None:
            return super().predict_positions(grid, gripper, state, centres_mm, dp_bar)
        zg, zc, d = float(state["z_grasp_mm"]), float(state["z_comb_mm"]), float(state["diameter_mm"])
        region_d = float(state.get("region_diameter_mm", gripper.diameter_mm))
        connectivity = int(state.get("connectivity", 8))
        combine = str(state.get("combine", "top"))
        seg_region = str(state.get("segment_region", "disc"))
        wins = positions.Windows(grid, gripper.diameter_mm)
        structure = contact._STRUCTURE[connectivity]
        base = {"fit": state.get("fit", "linear"), "d_grid_mm": grid.d_grid_mm, "z_stat": float(state["z_stat"]),
                "z_grasp_mm": zg, "z_comb_mm": zc, "diameter_mm": d, "coefficients": list(state["coefficients"])}

        def masks(radius, inside):
            segmentable, _, in_d = positions.region_masks(radius, inside, region_d, d, seg_region)
            return segmentable, in_d, int(in_d.sum())

        out = []
        for centre in centres_mm:
            try:
                w = wins.window((float(centre[0]), float(centre[1])), masks)
                if w is None:
                    out.append(self.predict(grid.cut(gripper.diameter_mm, (float(centre[0]), float(centre[1]))),
                                            gripper, state, dp_bar))
                    continue
                segmentable, in_d, n_total = w.masks
                graspable = segmentable & np.isfinite(w.h_mm) & (w.roughness_mm <= zg)
                labels, n = ndimage.label(graspable, structure=structure)
                n_contact = 0
                if n:
                    if combine == "top":  # a segment joins iff one of its cells lies within Z_comb of the top
                        top = float(w.h_mm[graspable].max())
                        keep = np.zeros(n + 1, bool)
                        keep[labels[graspable & (w.h_mm >= top - zc - contact.EPS_MM)]] = True
                    else:
                        maxima = np.asarray(ndimage.maximum(w.h_mm, labels, index=np.arange(1, n + 1)), float)
                        keep = np.concatenate([[False], contact.contact_segments(maxima, zc, combine)])
                    n_contact = int((keep[labels] & in_d).sum())
                s = float(n_contact / max(n_total, 1))  # Eq. 3: S_a_extended = n_contact / n_total
                c = float(fits.predict_c(s, state["coefficients"]))
                out.append(self.answer(c, gripper, dp_bar, {"s_a_extended": s, "n_total": n_total, **base}))
            except Exception as exc:  # noqa: BLE001 - one position's failure is that position's
                out.append(Prediction(self.name, None, dp_bar or gripper.dp_max_bar, None, None, error=str(exc)))
        return out
