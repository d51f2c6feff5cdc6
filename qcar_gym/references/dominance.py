"""Non-dominated filtering of objective vectors (minimised)."""

from __future__ import annotations

import numpy as np


def nondominated_mask(F: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows of ``F`` ``(n, k)`` (minimised) that no other row dominates.

    Of identical rows only the first is kept. Two objectives: ``O(n log n)`` (a sweep over the rows sorted by
    ``(f1, f2)``: a row survives when its ``f2`` is below every ``f2`` before it); more: ``O(n^2 k)``.
    """
    F = np.asarray(F, dtype=float)
    if F.ndim != 2:
        raise ValueError(f"F has shape {F.shape}; allowed: (n, k)")
    n = F.shape[0]
    if F.shape[1] == 2 and n:
        order = np.lexsort((F[:, 1], F[:, 0]))  # stable: of identical rows the first comes first
        f2 = F[order, 1]
        before = np.concatenate([[np.inf], np.minimum.accumulate(f2)[:-1]])
        keep = np.zeros(n, dtype=bool)
        keep[order] = f2 < before
        return keep
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        le = np.all(F <= F[i], axis=1)
        lt = np.any(F < F[i], axis=1)
        if np.any(le & lt):
            keep[i] = False
            continue
        same = np.flatnonzero(np.all(F == F[i], axis=1))
        if same[0] != i:
            keep[i] = False
    return keep


__all__ = ["nondominated_mask"]
