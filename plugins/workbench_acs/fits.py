"""The three fits of S_a_extended to C_combined (paper Eq. 4-6), vectorised over every parameter combination and
cut-off diameter at once, and the ranking by RMSE in newtons at the gripper's maximum pressure difference.

Least squares in a Gram-Schmidt basis (1, S - mean S, S^2 projected off both) so that a degenerate column (every
object with the same S, or only two distinct values for the quadratic) drops out instead of breaking a solve.
Predictions are clipped to [0, 1] (C_combined's range, as `Method.answer` does) before the RMSE is taken, so the
ranked figure is the error of what `predict` would answer.
"""

from __future__ import annotations

import numpy as np

FITS = ("unmodified", "linear", "quadratic")
_TINY = 1e-10


def _coefficients(S: np.ndarray, C: np.ndarray, fit: str) -> np.ndarray:
    """Polynomial coefficients, highest power first, for S of shape (n_obj, ...): (..., n_coef)."""
    n = S.shape[0]
    cm = C.mean()
    if fit == "unmodified":
        # Eq. 4: C = max(C_experimental) * S
        return np.full(S.shape[1:] + (1,), C.max())
    m1 = S.mean(axis=0)
    u1 = S - m1
    ss1 = np.einsum("i...,i...->...", u1, u1)
    ok1 = ss1 > _TINY
    cc = (C - cm).reshape((n,) + (1,) * (S.ndim - 1))
    b1 = np.where(ok1, np.einsum("i...,i...->...", u1, cc) / np.where(ok1, ss1, 1.0), 0.0)
    if fit == "linear":
        # Eq. 5: C = a S + b
        return np.stack([b1, cm - b1 * m1], axis=-1)
    if fit != "quadratic":
        raise ValueError(f"unknown fit {fit!r} (use one of {', '.join(FITS)})")
    S2 = S * S
    m2 = S2.mean(axis=0)
    g = np.where(ok1, np.einsum("i...,i...->...", S2, u1) / np.where(ok1, ss1, 1.0), 0.0)
    u2 = S2 - m2 - g * u1
    ss2 = np.einsum("i...,i...->...", u2, u2)
    ok2 = ok1 & (ss2 > _TINY)
    b2 = np.where(ok2, np.einsum("i...,i...->...", u2, cc) / np.where(ok2, ss2, 1.0), 0.0)
    # Eq. 6: C = a S^2 + b S + c, from cm + b1 (S - m1) + b2 (S^2 - m2 - g (S - m1))
    return np.stack([b2, b1 - b2 * g, cm - b1 * m1 - b2 * m2 + b2 * g * m1], axis=-1)


def predict_c(S, coefficients) -> np.ndarray:
    """C_combined from S_a_extended with polynomial coefficients (highest power first), clipped to [0, 1]."""
    S = np.asarray(S, float)
    coef = np.asarray(coefficients, float)
    if coef.shape[-1] == 1:  # Eq. 4 stores its one factor max(C): C = max(C) * S
        out = coef[..., 0] * S
    else:
        out = np.zeros(np.broadcast_shapes(S.shape, coef.shape[:-1]))
        for k in range(coef.shape[-1]):  # Horner
            out = out * S + coef[..., k]
    return np.clip(out, 0.0, 1.0)


def rmse_c(S: np.ndarray, C: np.ndarray, fit: str) -> tuple[np.ndarray, np.ndarray]:
    """RMSE of C for every (combination, diameter): S (n_obj, n_combo, n_diam) -> (rmse, coefficients)."""
    coef = _coefficients(S, C, fit)
    pred = predict_c(S, coef)
    res = pred - C.reshape((-1,) + (1,) * (S.ndim - 1))
    return np.sqrt(np.einsum("i...,i...->...", res, res) / S.shape[0]), coef


def search(table: np.ndarray, C, newtons_per_c: float, fits=FITS, chunk: int = 48, progress=None) -> dict:
    """Rank every (combination, diameter) for each fit by RMSE in N. Returns, per fit, the RMSE array
    (n_combo, n_diam) in N, the best (combo, diameter) index and its coefficients."""
    C = np.asarray(C, float)
    n_obj, n_combo, n_diam = table.shape
    if n_obj != len(C):
        raise ValueError("one measured C_combined per object")
    rmse = {f: np.empty((n_combo, n_diam)) for f in fits}
    n_chunks = -(-n_combo // chunk)
    for k, lo in enumerate(range(0, n_combo, chunk)):
        S = table[:, lo : lo + chunk, :].astype(np.float64)
        for f in fits:
            r, _ = rmse_c(S, C, f)
            rmse[f][lo : lo + chunk] = r * newtons_per_c  # RMSE in N at dp_max: C x dp_max x A_tmax
        if progress:
            progress(k + 1, n_chunks, "fits")
    out = {}
    for f in fits:
        flat = int(np.argmin(rmse[f]))
        ci, di = np.unravel_index(flat, rmse[f].shape)
        coef = _coefficients(table[:, ci, di].astype(np.float64), C, f)
        out[f] = {"rmse_n": rmse[f], "combo": int(ci), "diameter_index": int(di),
                  "best_rmse_n": float(rmse[f][ci, di]), "coefficients": [float(c) for c in coef]}
    return out
