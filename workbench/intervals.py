"""Calibrated uncertainty: split-conformal intervals on C_combined from out-of-fold residuals.

For a method fitted on a training set, its interval half-width q is the conformal quantile of the absolute
residuals of predictions for objects it did not see: K-fold cross-validation inside the training set (the held-out
object of a leave-one-out never takes part, so a validated interval is honest). With level 1 - alpha and n
residuals, q is the ceil((n + 1)(1 - alpha))-th smallest |residual| (the largest one when that exceeds n).
"""

from __future__ import annotations

import math

import numpy as np

from .methods import TrainingSet


def conformal_q(residuals, level: float = 0.9) -> float:
    r = np.sort(np.abs(np.asarray([x for x in residuals if x is not None and math.isfinite(x)], float)))
    if len(r) == 0:
        return float("nan")
    k = math.ceil((len(r) + 1) * level)
    return float(r[min(k, len(r)) - 1])


def folds(training: TrainingSet, k: int) -> list[tuple[TrainingSet, TrainingSet]]:
    """Deterministic K folds (by name order, round robin): (fit on, predict) pairs. Objects of one geometry
    share a fold, so a copy of a part is never fitted on while the part is predicted."""
    keys = []  # one per geometry, in name order
    for o in sorted(training, key=lambda o: o.name):
        key = getattr(o, "geometry_hash", None) or ("name", o.name)
        if key not in keys:
            keys.append(key)
    k = max(2, min(k, len(keys)))
    fold_of = {key: i % k for i, key in enumerate(keys)}

    def fold(o):
        return fold_of[getattr(o, "geometry_hash", None) or ("name", o.name)]

    return [(TrainingSet([o for o in training if fold(o) != i], training.name),
             TrainingSet([o for o in training if fold(o) == i], training.name)) for i in range(k)]


def cv_predictions(method, training: TrainingSet, gripper, predict_c, k: int = 5, progress=None) -> list:
    """Out-of-fold (object, predicted C) pairs of `method` on `training`, each object predicted by a fit on the
    folds without it; `predict_c(method, obj, state)` returns the C the method predicts for an object."""
    out = []
    pairs = folds(training, k)
    for i, (fit_on, held) in enumerate(pairs):
        state = method.fit(fit_on, gripper)
        for obj in held:
            out.append((obj, predict_c(method, obj, state)))
        if progress:
            progress(i + 1, len(pairs), "interval folds")
    return out


def cv_residuals(method, training: TrainingSet, gripper, predict_c, k: int = 5, progress=None) -> list[float]:
    """Out-of-fold residuals (predicted - measured C) of `method` on `training`."""
    return [None if c is None else c - o.c_combined
            for o, c in cv_predictions(method, training, gripper, predict_c, k, progress)]


# ----------------------------------------------------------------------------- per-part (normalised) intervals
# Normalised split-conformal (Papadopoulos et al.; Lei et al. 2018): score s = |r| / sigma(x), interval c ± q sigma(x)
# with q the conformal quantile of the scores. sigma is a residual-scale model on the part's features; it is fitted
# on out-of-fold residuals, and each calibration score uses a sigma fitted without that object (jackknife), so a
# residual never scales itself. Coverage stays distribution-free up to that approximation and is measured in LOO.

FEATURES = ("c_pred", "s_a_permeability_porous", "contact_fraction", "relief_mm")
SCALE_K = (3, 5, 8)  # neighbours tried for the scale model, chosen inside the training set (narrowest intervals)
SCALE_NOVELTY = (0.0, 0.5, 1.0)  # weight of the distance to the nearest training objects in sigma


def part_features(grid, gripper) -> dict:
    """What the residual scale may depend on, from the part's default grid: how open the porous area is, how much
    of the gripper disc touches the part, and its relief (5-95 % height span in the disc, mm)."""
    disc = grid.cut(gripper.diameter_mm)
    inside = disc.inside_mask
    solid = inside & ~disc.permeable
    heights = disc.height_mm[solid]
    relief = float(np.percentile(heights, 95) - np.percentile(heights, 5)) if heights.size else 0.0
    return {"s_a_permeability_porous": float(grid.s_a_permeability(gripper.porous_diameter_mm)),
            "contact_fraction": float(solid.sum() / inside.sum()) if inside.sum() else 0.0,
            "relief_mm": relief}


def feature_vector(c_pred: float, features: dict | None) -> list[float] | None:
    if features is None or c_pred is None:
        return None
    try:
        return [float(c_pred)] + [float(features[k]) for k in FEATURES[1:]]
    except (KeyError, TypeError, ValueError):
        return None


class ScaleModel:
    """sigma(x): the mean |residual| of the k nearest training objects (standardised features), times
    (1 + novelty * distance to them / their typical distance), never below a floor (a tenth of the median |r|)."""

    def __init__(self, x, abs_r, k: int = 5, novelty: float = 0.5):
        self.x = np.asarray(x, float).reshape(len(abs_r), -1)
        self.abs_r = np.abs(np.asarray(abs_r, float))
        self.mean = self.x.mean(axis=0)
        self.std = self.x.std(axis=0)
        self.std[~(self.std > 1e-12)] = 1.0
        self.k = int(max(1, min(k, len(self.abs_r))))
        self.novelty = float(novelty)
        self.floor = max(0.1 * float(np.median(self.abs_r)), 1e-4)
        # the training objects standardised, and their distances to each other (with and without each one's to
        # itself): built once here, used by the typical distance and by every sigma of them
        self._zt = self._z(self.x)
        self._d = _distances(self._zt, self._zt)
        self._d_others = self._d.copy()
        np.fill_diagonal(self._d_others, np.inf)
        kk = min(self.k, max(1, len(self._zt) - 1))
        near = np.sort(self._d_others, axis=1)[:, :kk]
        self.typical_d = float(np.median(near[np.isfinite(near)])) if np.isfinite(near).any() else 1.0
        self.typical_d = self.typical_d if self.typical_d > 1e-9 else 1.0

    def _z(self, x):
        return (np.atleast_2d(np.asarray(x, float)) - self.mean) / self.std

    def sigma(self, x, exclude: int | None = None) -> np.ndarray:
        d = _distances(self._z(x), self._zt)
        if exclude is not None:
            d[:, exclude] = np.inf
        k = min(self.k, int(np.isfinite(d[0]).sum()) or 1)
        idx = np.argsort(d, axis=1)[:, :k]
        near_r = self.abs_r[idx].mean(axis=1)
        near_d = np.take_along_axis(d, idx, axis=1).mean(axis=1)
        s = near_r * (1.0 + self.novelty * near_d / self.typical_d)
        return np.maximum(s, self.floor)

    def nearest_distance(self, x) -> float:
        """Mean standardised distance to the k nearest training objects over their typical distance: about 1 for
        a part like the training data, well above for one unlike any."""
        d = np.sort(_distances(self._z(x), self._zt), axis=1)[:, :self.k]
        return float(d.mean() / self.typical_d)

    def sigma_each(self, exclude_self: bool = False) -> np.ndarray:
        """`[sigma(x_i, exclude=i if exclude_self else None)[0] for every training x_i]` as one array operation
        (the same figures: each row is reduced and sorted as its own call does); one call per row where the rows
        would not all keep the same k."""
        d = self._d_others if exclude_self else self._d
        finite = np.isfinite(d).sum(axis=1)
        if not (finite == finite[0]).all():
            return np.array([self.sigma(xi, exclude=i if exclude_self else None)[0] for i, xi in enumerate(self.x)])
        k = min(self.k, int(finite[0]) or 1)
        idx = np.argsort(d, axis=1)[:, :k]
        near_r = self.abs_r[idx].mean(axis=1)
        near_d = np.take_along_axis(d, idx, axis=1).mean(axis=1)
        return np.maximum(near_r * (1.0 + self.novelty * near_d / self.typical_d), self.floor)

    def jackknife_scores(self) -> np.ndarray:
        """|r_i| / sigma_{-i}(x_i): each object's score with a scale model that never saw it."""
        return self.abs_r / self.sigma_each(exclude_self=True)

    def to_dict(self) -> dict:
        return {"features": list(FEATURES), "x": self.x.tolist(), "abs_r": self.abs_r.tolist(), "k": self.k,
                "novelty": self.novelty}

    @classmethod
    def from_dict(cls, d: dict) -> "ScaleModel":
        return cls(d["x"], d["abs_r"], d["k"], d["novelty"])


def _distances(z, zt) -> np.ndarray:
    """Euclidean distances between the rows of z and those of zt."""
    return np.sqrt(((z[:, None, :] - zt[None, :, :]) ** 2).sum(-1))


def fit_normalised(x, residuals, level: float = 0.9) -> dict | None:
    """A normalised conformal interval model from out-of-fold residuals and each object's feature vector; None
    when too few objects have both. The scale model's k and novelty weight are chosen here (on these residuals
    only) for the narrowest mean interval; returns {"kind", "q_norm", "scale", "level", "n", "q_c"}."""
    pairs = [(xi, ri) for xi, ri in zip(x, residuals)
             if xi is not None and ri is not None and math.isfinite(ri) and all(map(math.isfinite, xi))]
    if len(pairs) < 6:
        return None
    xs = [p[0] for p in pairs]
    rs = [p[1] for p in pairs]
    best = None
    for k in SCALE_K:
        for nov in SCALE_NOVELTY:
            model = ScaleModel(xs, rs, k, nov)
            q = conformal_q(model.jackknife_scores(), level)
            width = q * float(np.mean(model.sigma_each()))
            if best is None or width < best[0] - 1e-12:
                best = (width, q, model)
    _, q, model = best
    return {"kind": "normalised", "q_norm": q, "scale": model.to_dict(), "level": level, "n": len(rs),
            "q_c": conformal_q(rs, level)}


def interval_for(iv: dict, c: float, features: dict | None) -> tuple[list[float], dict]:
    """[low, high] of C for a prediction c under a stored interval model, and what it was made of. A normalised
    model without the part's features falls back to its global half-width q_c."""
    vec = feature_vector(c, features) if iv.get("kind") == "normalised" else None
    if vec is not None and iv.get("scale"):
        model = ScaleModel.from_dict(iv["scale"])
        half = float(iv["q_norm"]) * float(model.sigma(vec)[0])
        info = {"interval_kind": "normalised", "interval_half_width_c": half,
                "novelty": model.nearest_distance(vec)}
    else:
        half = float(iv["q_c"])
        info = {"interval_kind": "global", "interval_half_width_c": half}
    info["interval_level"] = iv.get("level")
    return [max(0.0, c - half), min(1.0, c + half)], info
