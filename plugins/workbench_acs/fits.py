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
_LANES = 64  # a multiple of any SIMD width numpy's loops use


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


def _sse_clipped(pred: np.ndarray, C: np.ndarray) -> np.ndarray:
    """sum_i (clip(pred_i, 0, 1) - C_i)^2 over the object axis, in place on `pred`."""
    np.clip(pred, 0.0, 1.0, out=pred)
    np.subtract(pred, C.reshape((-1,) + (1,) * (pred.ndim - 1)), out=pred)
    return np.einsum("i...,i...->...", pred, pred)


def _rmse_all(S: np.ndarray, C: np.ndarray, fits) -> dict:
    """`rmse_c(S, C, f)[0]` for every fit of `fits` with the same arithmetic, operation for operation (the same
    figures to the last bit), but the terms the linear and quadratic fits share computed once and every
    intermediate the size of S written in place: the search runs through a table of 31 x 720 x 1001 entries once
    per fit of a leave-one-out validation (each fold and interval fold), and fresh temporaries of that size were
    most of its time."""
    n = S.shape[0]
    out = {}
    if "unmodified" in fits:  # Eq. 4
        pred = np.multiply(np.full(S.shape[1:], C.max()), S)
        out["unmodified"] = np.sqrt(_sse_clipped(pred, C) / n)
    if "linear" not in fits and "quadratic" not in fits:
        return out
    cm = C.mean()
    m1 = S.mean(axis=0)
    u1 = S - m1
    ss1 = np.einsum("i...,i...->...", u1, u1)
    ok1 = ss1 > _TINY
    cc = (C - cm).reshape((n,) + (1,) * (S.ndim - 1))
    safe1 = np.where(ok1, ss1, 1.0)
    b1 = np.where(ok1, np.einsum("i...,i...->...", u1, cc) / safe1, 0.0)
    if "linear" in fits:  # Eq. 5, coefficients [b1, cm - b1 m1] evaluated by Horner as predict_c does
        pred = np.multiply(b1, S)
        np.add(pred, cm - b1 * m1, out=pred)
        out["linear"] = np.sqrt(_sse_clipped(pred, C) / n)
    if "quadratic" in fits:  # Eq. 6
        S2 = S * S
        m2 = S2.mean(axis=0)
        g = np.where(ok1, np.einsum("i...,i...->...", S2, u1) / safe1, 0.0)
        u2 = S2 - m2
        u1 *= g  # u1 is not needed after this
        u2 -= u1
        ss2 = np.einsum("i...,i...->...", u2, u2)
        ok2 = ok1 & (ss2 > _TINY)
        b2 = np.where(ok2, np.einsum("i...,i...->...", u2, cc) / np.where(ok2, ss2, 1.0), 0.0)
        del u2, S2
        pred = np.multiply(b2, S)
        np.add(pred, b1 - b2 * g, out=pred)
        pred *= S
        np.add(pred, cm - b1 * m1 - b2 * m2 + b2 * g * m1, out=pred)
        out["quadratic"] = np.sqrt(_sse_clipped(pred, C) / n)
    return out


def distinct_columns(table: np.ndarray):
    """(first, inverse): `table[:, first]` holds each distinct column (an entry's values over the objects) of a
    (n_obj, n_entries) table once, and `table[:, first][:, inverse]` is the table again; None when nothing
    repeats. A third of the acs table's (combination, diameter) entries are distinct (a larger Z_comb joining no
    further segment, neighbouring diameters holding the same cells), and every figure of an entry is a function
    of its column alone. Columns are grouped by a hash of their bits and each group then checked equal, so a
    hash collision can only cost the saving, never a wrong figure."""
    n, e = table.shape
    bits = np.ascontiguousarray(table).view(np.uint32 if table.dtype.itemsize == 4 else np.uint64)
    sig = np.zeros(e, np.uint64)
    for i in range(n):  # a polynomial hash of the column's bits, wrapping in 64 bits
        sig *= np.uint64(0x100000001B3)
        sig ^= bits[i].astype(np.uint64)
    _, first, inverse = np.unique(sig, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    if len(first) > 0.9 * e or not np.array_equal(table[:, first[inverse]], table):
        return None
    return first, inverse


def search(table: np.ndarray, C, newtons_per_c: float, fits=FITS, chunk: int = 48, progress=None,
           distinct=None) -> dict:
    """Rank every (combination, diameter) for each fit by RMSE in N. Returns, per fit, the RMSE array
    (n_combo, n_diam) in N, the best (combo, diameter) index and its coefficients.

    Each distinct column of the table is fitted once (`distinct_columns`); every entry gets its column's figures,
    so the arrays, the ranking and its ties (the first entry of the smallest RMSE) are those of fitting each.
    `distinct`: the grouping of a table these rows were taken from (columns equal over more objects are equal
    over fewer), to save finding it again; None: found here."""
    C = np.asarray(C, float)
    n_obj, n_combo, n_diam = table.shape
    if n_obj != len(C):
        raise ValueError("one measured C_combined per object")
    flat_table = table.reshape(n_obj, n_combo * n_diam)
    distinct = distinct_columns(flat_table) if distinct is None else distinct or None
    cols = flat_table if distinct is None else flat_table[:, distinct[0]]
    n_cols = cols.shape[1]
    step = chunk * n_diam
    rmse = {f: np.empty(n_cols) for f in fits}
    n_chunks = -(-n_cols // step)
    for k, lo in enumerate(range(0, n_cols, step)):
        S = cols[:, lo : lo + step].astype(np.float64)
        width = S.shape[1]
        if width % _LANES:  # numpy's vector loops round an entry apart from its scalar tail: no entry in a tail
            S = np.concatenate([S, np.repeat(S[:, -1:], _LANES - width % _LANES, axis=1)], axis=1)
        for f, r in _rmse_all(S, C, fits).items():
            rmse[f][lo : lo + step] = r[:width] * newtons_per_c  # RMSE in N at dp_max: C x dp_max x A_tmax
        if progress:
            progress(k + 1, n_chunks, "fits")
    out = {}
    for f in fits:
        full = (rmse[f] if distinct is None else rmse[f][distinct[1]]).reshape(n_combo, n_diam)
        flat = int(np.argmin(full))
        ci, di = np.unravel_index(flat, full.shape)
        coef = _coefficients(table[:, ci, di].astype(np.float64), C, f)
        out[f] = {"rmse_n": full, "combo": int(ci), "diameter_index": int(di),
                  "best_rmse_n": float(full[ci, di]), "coefficients": [float(c) for c in coef]}
    return out
