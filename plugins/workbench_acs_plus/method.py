"""acs extensions of paper 4.3-4.5 as workbench methods: a few features of the contact area (enclosed pockets,
porous-area vs rim contact, graded graspability), a ridge regression to C_combined, and a small search over the
acs settings ranked by the training set's own leave-one-out (PRESS) error. Everything is fitted inside `fit`."""

from __future__ import annotations

import datetime as _dt
from itertools import product

import numpy as np

from workbench import cache
from workbench.cache import grid_memo
from workbench.errors import MethodError
from workbench.grid import GridParams
from workbench.methods import Method, Prediction
from workbench_acs import contact, positions

from . import features, regress, table

DEFAULT_SPACE = {
    "d_grid_mm": [1.0, 2.0],
    "z_stat": [0.2, 0.5],
    "z_grasp_mm": [2.0, 3.0, 5.0, 8.0, 12.0],
    "z_comb_mm": [0.0, 2.0, 5.0, 10.0, 20.0],
    "ridge": [0.0, 0.001, 0.01],
}
FAST_SPACE = {
    "d_grid_mm": [1.0],
    "z_stat": [0.5],
    "z_grasp_mm": [3.0, 5.0, 8.0],
    "z_comb_mm": [2.0, 10.0, 20.0],
    "ridge": [0.001],
}
GRADED_WIDTHS_MM = [0.0, 1.0, 2.0, 4.0]  # 0: the binary rule stays a candidate
FAST_GRADED_WIDTHS_MM = [0.0, 2.0]


def _broadcast(counts: dict) -> dict:
    """Give the porous counts and totals the diameter axis of the per-diameter counts (the last axis)."""
    nd = counts["contact"].ndim
    out = dict(counts)
    for kind in features.COUNT_KINDS:
        out[f"{kind}_porous"] = np.asarray(counts[f"{kind}_porous"], float)[..., None]
    t = np.asarray(counts["total"], float)
    tp = np.asarray(counts["total_porous"], float)
    if t.ndim == 3:  # training: (n, set, diam) -> (n, set, 1, 1, diam); porous (n, set) -> (n, set, 1, 1, 1)
        out["total"] = t[:, :, None, None, :]
        out["total_porous"] = tp[:, :, None, None, None]
    else:
        out["total"], out["total_porous"] = t, tp
    assert out["contact"].ndim == nd
    return out


ROWS = "acs_plus_features"  # the core memory cache's namespace for each object's feature row


def _training_features(training, space, pairs, names, progress=None, workers=None) -> np.ndarray:
    """X (n, set, pair, z_comb, diameter, feature) of the training objects. Each object's row is a function of its
    geometry and the space alone (the features are element-wise ratios of its counts), so it is kept in memory
    and a leave-one-out fold stacks the rows of its objects instead of gathering 2,480 count blocks again."""
    suffix = cache.array_key([space.grid_params(dg, zs).key() for dg, zs in space.grid_settings],
                             [space.block_key(*pair) for pair in pairs], list(names))
    keys = [cache.array_key(o.geometry_hash, suffix) for o in training]
    rows = [cache.recall(ROWS, k) for k in keys]
    todo = [i for i, r in enumerate(rows) if r is None]
    if todo:
        counts = _broadcast(table.training_counts([training[i] for i in todo], space, pairs, progress, workers))
        X = np.stack([features.feature_values(counts, f, graded=True) for f in names], axis=-1)
        for j, i in enumerate(todo):
            rows[i] = X[j].copy()
            cache.remember(ROWS, keys[i], rows[i])
    return np.stack(rows)


class AcsPlus(Method):
    name = "acs-plus"
    order = 20  # beyond the paper
    description = ("acs with enclosed pockets (4.3), porous-area vs rim weighting (4.4) and graded borders (4.5), "
                   "ridge-fitted, settings ranked by leave-one-out inside the training set")
    needs_training = True
    stores_state = True
    FEATURES = ["s_porous", "s_rim", "pocket"]
    WIDTHS = GRADED_WIDTHS_MM
    FAST_WIDTHS = FAST_GRADED_WIDTHS_MM

    @classmethod
    def default_params(cls) -> dict:
        return {
            "features": list(cls.FEATURES),
            **{k: list(v) for k, v in DEFAULT_SPACE.items()},
            "width_mm": list(cls.WIDTHS),
            "diameter_min_mm": 100.0,
            "diameter_max_mm": 0.0,  # 0: the gripper's diameter
            "diameter_step_mm": 2.5,
            "porous_diameter_mm": 0.0,  # 0: the gripper's porous diameter
            "clip_to_training": True,  # answer within [min, max] of the training C (no extrapolation)
            "average_top": 10,  # predict with the mean of the best this many candidates (1: the best only)
            "select": "press",  # rank candidates by "press" (leave-one-out inside training) or "rmse" (in-sample)
            "connectivity": 8,
            "combine": "top",
            "builder": "raster",
            "workers": 0,
        }

    @classmethod
    def fast_params(cls) -> dict:
        return {**{k: list(v) for k, v in FAST_SPACE.items()}, "width_mm": list(cls.FAST_WIDTHS)}

    # ------------------------------------------------------------------------------------------------ settings
    def _feature_names(self) -> list[str]:
        names = [str(f) for f in self.params["features"]]
        bad = [f for f in names if f not in features.FEATURES]
        if bad or not names:
            raise MethodError(f"{self.name}: features must be some of {', '.join(features.FEATURES)}")
        return names

    def space(self, gripper) -> table.Space:
        p = self.params
        try:
            return table.Space(tuple(p["d_grid_mm"]), tuple(p["z_stat"]), tuple(p["z_grasp_mm"]),
                               tuple(p["width_mm"]), tuple(p["z_comb_mm"]), float(p["diameter_min_mm"]),
                               float(p["diameter_max_mm"] or gripper.diameter_mm), float(p["diameter_step_mm"]),
                               float(gripper.diameter_mm),
                               float(p["porous_diameter_mm"] or gripper.porous_diameter_mm),
                               int(p["connectivity"]), str(p["combine"]), str(p["builder"]))
        except ValueError as exc:
            raise MethodError(f"{self.name}: {exc}") from None

    def grid_params(self, gripper, state) -> GridParams:
        if not state:
            return GridParams(d_grid_mm=1.0, z_stat=0.5, builder=self.params["builder"])
        return GridParams(d_grid_mm=float(state["d_grid_mm"]), z_stat=float(state["z_stat"]),
                          builder=str(state.get("builder", "raster")))

    # ------------------------------------------------------------------------------------------------ fit
    def fit(self, training, gripper, progress=None) -> dict:
        if len(training) < 4:
            raise MethodError(f"{self.name}: needs at least 4 training objects (got {len(training)})")
        names = self._feature_names()
        space = self.space(gripper)
        pairs = list(product(space.z_grasp_mm, space.width_mm))
        workers = int(self.params["workers"]) or None
        X = _training_features(training, space, pairs, names, progress, workers)
        n = X.shape[0]
        shape = X.shape[1:-1]  # (set, pair, z_comb, diameter)
        Xb = X.reshape(n, -1, len(names)).transpose(1, 0, 2)
        C = np.array([o.c_combined for o in training], float)
        newtons_per_c = gripper.force_n(1.0)
        select = str(self.params["select"])
        if select not in ("press", "rmse"):
            raise MethodError(f"{self.name}: select must be 'press' or 'rmse'")
        coefs, scores, presses, rmses = [], [], [], []
        lams = [float(v) for v in self.params["ridge"]]
        for coef, press, rmse in regress.ridge_press_each(Xb, C, lams):
            coefs.append(coef), presses.append(press), rmses.append(rmse)
            scores.append(press if select == "press" else rmse)
        coefs, scores, presses, rmses = map(np.stack, (coefs, scores, presses, rmses))  # (n_lambda, B, ...)
        n_b = Xb.shape[0]
        flat_best = int(np.argmin(scores.ravel()))
        i_set = np.unravel_index(flat_best % n_b, shape)[0]
        # the members: the `average_top` best candidates on the best one's grid (predict gets one grid)
        same_grid = (np.unravel_index(np.arange(n_b), shape)[0] == i_set)[None, :].repeat(len(lams), 0).ravel()
        order = np.argsort(np.where(same_grid, scores.ravel(), np.inf), kind="stable")
        k = max(1, int(self.params["average_top"]))
        members = []
        for flat in order[:k]:
            il, ib = divmod(int(flat), n_b)
            _, i_pair, i_zc, i_d = np.unravel_index(ib, shape)
            zg, w = pairs[i_pair]
            members.append({"z_grasp_mm": float(zg), "width_mm": float(w), "z_comb_mm": float(space.z_comb_mm[i_zc]),
                            "diameter_mm": float(space.diameters_mm[i_d]), "ridge": lams[il],
                            "coefficients": [float(c) for c in coefs[il, ib]],
                            "press_rmse_n": float(presses[il, ib]) * newtons_per_c, "_b": ib})
        lo, hi = (float(C.min()), float(C.max())) if self.params["clip_to_training"] else (0.0, 1.0)
        fitted_each = np.array([[regress.predict_c(Xb[m["_b"]][j], m["coefficients"], lo, hi) for j in range(n)]
                                for m in members])
        fitted = fitted_each.mean(axis=0)
        x_best = Xb[members[0]["_b"]]
        for m in members:
            del m["_b"]
        d_grid, z_stat = space.grid_settings[i_set]
        return {
            "features": names,
            **{k_: v for k_, v in members[0].items() if k_ != "press_rmse_n"},  # the best member, for display
            "members": members,  # predict answers the mean of the members' clipped predictions
            "d_grid_mm": float(d_grid), "z_stat": float(z_stat),
            "region_diameter_mm": space.region_diameter_mm, "porous_diameter_mm": space.porous_diameter_mm,
            "connectivity": space.connectivity, "combine": space.combine, "builder": space.builder,
            "select": select,
            "c_range": [lo, hi],  # predictions are clipped to it
            "press_rmse_n": members[0]["press_rmse_n"],  # leave-one-out inside training, best member
            "rmse_n": float(np.sqrt(((fitted - C) ** 2).mean())) * newtons_per_c,  # in-sample, the average
            "n_objects": n,
            "training_fingerprint": training.fingerprint() if hasattr(training, "fingerprint") else "",
            "calibrated_at": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "report": {"n_candidates": int(n_b) * len(lams),
                       "search_space": space.to_dict(),
                       "objects": [{"name": o.name, "measured_c": float(o.c_combined), "fitted_c": float(fitted[j]),
                                    "features": dict(zip(names, map(float, x_best[j])))}
                                   for j, o in enumerate(training)]},
        }

    # ------------------------------------------------------------------------------------------------ predict
    @staticmethod
    def members(state) -> list[dict]:
        keys = ("z_grasp_mm", "width_mm", "z_comb_mm", "diameter_mm", "coefficients")
        return state.get("members") or [{k: state[k] for k in keys if k in state}]

    def prepare(self, grid, state):
        diameters = np.unique([float(m["diameter_mm"]) for m in self.members(state)])
        return contact.prepare(grid, diameters, float(state["region_diameter_mm"]), "disc", keep=True)

    def member_features(self, prep, state, memo=None, prep_key=None) -> list[dict]:
        """Every member's features (all of features.FEATURES) from one prepared grid. `memo`: a dict kept with
        the grid (`grid_memo`), where the counts of each (Z_grasp, width, Z_comb list) stay for the next state."""
        out, cache = [], {} if memo is None else memo
        zcs = sorted({float(v["z_comb_mm"]) for v in self.members(state)})
        settings = (tuple(zcs), float(state["porous_diameter_mm"]), int(state.get("connectivity", 8)),
                    str(state.get("combine", "top")))
        for m in self.members(state):
            key = (prep_key, float(m["z_grasp_mm"]), float(m["width_mm"]), settings)
            if key not in cache:
                cache[key] = (zcs, _broadcast(features.counts_table(
                    prep, key[1], key[2], zcs, *settings[1:])))
            zcs_, counts = cache[key]
            i_zc = zcs_.index(float(m["z_comb_mm"]))
            i_d = int(np.searchsorted(prep.diameters_mm, float(m["diameter_mm"])))
            out.append({f: float(features.feature_values(counts, f, graded=True)[i_zc, i_d])
                        for f in features.FEATURES})
        return out

    def feature_vector(self, grid, state) -> dict:
        """The best member's features of one grid (all of features.FEATURES)."""
        return self.member_features(self.prepare(grid, state), state)[0]

    def predict(self, grid, gripper, state, dp_bar=None, prep=None):
        if not state or "coefficients" not in state:
            raise MethodError(f"{self.name}: no calibration (run `workbench calibrate --method {self.name}`)")
        if prep is None:  # a whole grid: prepared once per member diameters, counts kept (`grid_memo`)
            memo = grid_memo(grid, "acs-plus")
            prep_key = (tuple(np.unique([float(m["diameter_mm"]) for m in self.members(state)])),
                        float(state["region_diameter_mm"]))
            if prep_key not in memo:
                memo[prep_key] = self.prepare(grid, state)
            values = self.member_features(memo[prep_key], state, memo, prep_key)
        else:
            values = self.member_features(prep, state)
        members = self.members(state)
        lo, hi = state.get("c_range", [0.0, 1.0])
        cs = [regress.predict_c([v[f] for f in state["features"]], m["coefficients"], lo, hi)
              for v, m in zip(values, members)]
        c = float(np.mean(cs))
        details = {**values[0], "features": list(state["features"]), "coefficients": list(state["coefficients"]),
                   "n_members": len(members), "c_members": cs,
                   **{k: state[k] for k in ("d_grid_mm", "z_stat", "z_grasp_mm", "width_mm", "z_comb_mm",
                                            "diameter_mm")}}
        return self.answer(c, gripper, dp_bar, details)

    def predict_positions(self, grid, gripper, state, centres_mm, dp_bar=None):
        """Placement: the answers of `predict(grid.cut(gripper.diameter_mm, centre))`, with the roughness computed
        once for the whole grid (`workbench_acs.positions`)."""
        if not state or "coefficients" not in state or grid.inside is not None:
            return super().predict_positions(grid, gripper, state, centres_mm, dp_bar)
        wins = positions.Windows(grid, gripper.diameter_mm)
        diameters = np.unique([float(m["diameter_mm"]) for m in self.members(state)])
        region_d = float(state["region_diameter_mm"])

        def masks(radius, inside):  # as contact.prepare forms them
            segmentable, region, _ = positions.region_masks(radius, inside, region_d, diameters.max(), "disc")
            bin_index = np.searchsorted(diameters / 2 + contact.EPS_MM, radius[region], side="left")
            total = np.cumsum(np.bincount(bin_index, minlength=len(diameters) + 1)[: len(diameters)])
            return segmentable, region, bin_index, total

        out = []
        for x, y in centres_mm:
            try:
                w = wins.window((float(x), float(y)), masks)
                if w is None:
                    out.append(self.predict(grid.cut(gripper.diameter_mm, (float(x), float(y))), gripper, state,
                                            dp_bar))
                    continue
                segmentable, region, bin_index, total = w.masks
                prep = contact.Prepared(w.h_mm, w.roughness_mm, segmentable, region, w.radius_mm, diameters,
                                        bin_index, total, None)
                out.append(self.predict(None, gripper, state, dp_bar, prep))
            except Exception as exc:  # noqa: BLE001 - one position's failure is that position's
                out.append(Prediction(self.name, None, dp_bar or gripper.dp_max_bar, None, None, error=str(exc)))
        return out


class AcsPockets(AcsPlus):
    name = "acs-pockets"
    description = "acs plus the enclosed-pocket fraction (paper 4.3) as a second, fitted feature"
    FEATURES = ["s", "pocket"]
    WIDTHS = [0.0]
    FAST_WIDTHS = [0.0]


class AcsWeighted(AcsPlus):
    name = "acs-weighted"
    description = "acs with contact under the porous area and on the rim weighted apart (paper 4.4), fitted"
    FEATURES = ["s_porous", "s_rim"]
    WIDTHS = [0.0]
    FAST_WIDTHS = [0.0]


class AcsGraded(AcsPlus):
    name = "acs-graded"
    description = "acs with a graded graspability per cell (paper 4.5): a smooth step in roughness of fitted width"
    FEATURES = ["s"]


METHODS = [AcsPockets, AcsWeighted, AcsGraded, AcsPlus]
