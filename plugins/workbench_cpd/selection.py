"""Choosing the similarity length by leave-one-out inside the training set that `fit` is given (paper 4.1's
"jack-knifing" of the similarity's weighting, done on the cached object-to-object residuals).

The length sets how sharply Eq. 7 prefers the most similar object (weights = softmax of -rms / length). It is
chosen as the one whose leave-one-out predictions of the training objects' C_combined are best, each training
object predicted from the others exactly as a new part would be. When `workbench validate` holds an object out,
`fit` never sees it, so this choice is made without the object it is then judged on.
"""

from __future__ import annotations

import numpy as np

LENGTHS_MM = (0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0)


def loo_predictions(rms_mm: np.ndarray, c: np.ndarray, length_mm: float, k: int, names=None) -> np.ndarray:
    """C_combined of each object predicted by Eq. 7 from the k most similar of the others."""
    n = len(c)
    names = list(names) if names is not None else [str(i) for i in range(n)]
    out = np.empty(n)
    for j in range(n):
        others = [i for i in range(n) if i != j]
        others.sort(key=lambda i: (rms_mm[j, i], names[i]))  # most similar first, ties by name (as predict)
        top = others[:k]
        s = np.exp(-rms_mm[j, top] / length_mm)
        out[j] = (s / s.sum()) @ c[top] if s.sum() > 0 else np.mean(c[top])  # Eq. 7
    return out


def select_length(rms_mm: np.ndarray, c: np.ndarray, k: int, lengths=LENGTHS_MM, names=None) -> tuple[float, dict]:
    """(the length with the smallest leave-one-out RMSE of C, {length: RMSE}); ties go to the longer length."""
    table = {}
    for length in lengths:
        pred = np.clip(loo_predictions(rms_mm, c, length, k, names), 0.0, 1.0)
        table[float(length)] = float(np.sqrt(np.mean((pred - c) ** 2)))
    best = min(table, key=lambda L: (round(table[L], 12), -L))
    return best, table
