"""The design box: validation and the maps between the unit cube and the box."""

from __future__ import annotations

import numpy as np


def as_bounds(bounds) -> np.ndarray:
    """Validate a box ``(d, 2)`` of finite ``[low, high]`` rows with ``low < high``; return a float copy."""
    b = np.array(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(f"bounds has shape {b.shape}; allowed: (d, 2) with d >= 1 rows [low, high]")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"bounds={b.tolist()} has non-finite entries; allowed: finite [low, high] rows")
    bad = np.flatnonzero(b[:, 0] >= b[:, 1])
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"bounds[{i}]={b[i].tolist()}: low must be < high")
    return b


def unit_to_box(U: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Map points of the unit cube ``[0, 1]^d`` affinely onto the box.

    ``U`` must lie in ``[0, 1]`` (checked: ``ValueError`` otherwise). The image is clipped to the box only to
    absorb float rounding of ``low + u * (high - low)`` at ``u = 1`` (at most an ulp or so); ``u = 0`` and
    ``u = 1`` map exactly onto the bounds.
    """
    U = np.asarray(U, dtype=float)
    if not np.all((U >= 0.0) & (U <= 1.0)):
        raise ValueError(f"unit-cube points outside [0, 1]: min {np.nanmin(U)}, max {np.nanmax(U)}")
    lo, hi = bounds[:, 0], bounds[:, 1]
    return np.clip(lo + U * (hi - lo), lo, hi)


def box_to_unit(X: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Inverse of :func:`unit_to_box` (up to rounding), clipped to ``[0, 1]``."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return np.clip((np.asarray(X, dtype=float) - lo) / (hi - lo), 0.0, 1.0)
