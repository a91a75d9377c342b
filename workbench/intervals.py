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


def cv_residuals(method, training: TrainingSet, gripper, predict_c, k: int = 5, progress=None) -> list[float]:
    """Out-of-fold residuals (predicted - measured C) of `method` on `training`; `predict_c(method, obj, state)`
    returns the C the method predicts for an object."""
    out = []
    pairs = folds(training, k)
    for i, (fit_on, held) in enumerate(pairs):
        state = method.fit(fit_on, gripper)
        for obj in held:
            c = predict_c(method, obj, state)
            out.append(None if c is None else c - obj.c_combined)
        if progress:
            progress(i + 1, len(pairs), "interval folds")
    return out
