"""Ridge regressions of C_combined on a few features, for thousands of candidate settings at once, ranked by their
leave-one-out (PRESS) error inside the training set.

Ranking by the in-sample RMSE would reward the candidate that best fits the noise of 30 objects, more so with
more features. The PRESS residual e_i / (1 - h_ii) (h the ridge hat matrix, intercept unpenalised) is the
residual the same regression would make on object i without it; it costs one k x k solve per candidate, so the
search stays closed-form. (It ignores the clipping of C to [0, 1]; the reported in-sample RMSE uses it.)
"""

from __future__ import annotations

import numpy as np

_TINY = 1e-9


def ridge_press(X: np.ndarray, C: np.ndarray, lam: float):
    """X (B, n, k) features of B candidates, C (n,): (coef (B, k+1) as [intercept, b_1..b_k], press_rmse (B,),
    rmse (B,) of the clipped in-sample fit)."""
    return ridge_press_each(X, C, [lam])[0]


def ridge_press_each(X: np.ndarray, C: np.ndarray, lams) -> list:
    """`ridge_press(X, C, lam)` for each lam, the centring and the Gram matrices X'X, X'C made once for all."""
    B, n, k = X.shape
    m = X.mean(axis=1, keepdims=True)
    Xc = X - m
    cm = C.mean()
    Cc = C - cm
    gram = np.einsum("bni,bnj->bij", Xc, Xc)
    rhs = np.einsum("bni,n->bi", Xc, Cc)
    Xc_t = np.transpose(Xc, (0, 2, 1))
    out = []
    for lam in lams:
        A = gram + (lam * n + _TINY) * np.eye(k)
        beta = np.linalg.solve(A, rhs[..., None])[..., 0]
        Ainv_x = np.linalg.solve(A, Xc_t)  # (B, k, n)
        h = 1.0 / n + np.einsum("bni,bin->bn", Xc, Ainv_x)
        fitted = cm + np.einsum("bni,bi->bn", Xc, beta)
        res = C[None, :] - fitted
        press = res / np.maximum(1.0 - h, 1e-6)
        press_rmse = np.sqrt((press ** 2).mean(axis=1))
        rmse = np.sqrt(((np.clip(fitted, 0, 1) - C[None, :]) ** 2).mean(axis=1))
        intercept = cm - np.einsum("bi,bi->b", m[:, 0, :], beta)
        out.append((np.concatenate([intercept[:, None], beta], axis=1), press_rmse, rmse))
    return out


def predict_c(x, coef, lo: float = 0.0, hi: float = 1.0) -> float:
    """C = b_0 + sum b_i x_i, clipped to [lo, hi] (at most C_combined's range [0, 1])."""
    coef = np.asarray(coef, float)
    return float(np.clip(coef[0] + np.dot(coef[1:], np.asarray(x, float)), max(lo, 0.0), min(hi, 1.0)))
