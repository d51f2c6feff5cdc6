"""The one map between agent actions in ``[-1, 1]^d`` and physical designs in a box.

Every environment of the package (single env, Gymnasium vector env, SB3 adapter) calls these functions, so the
map is defined exactly once:

    x = lo + (a + 1) / 2 * (hi - lo)            (float64, per coordinate)

An action component may exceed ``[-1, 1]`` by at most :data:`ACTION_TOLERANCE` (float32 rounding of an agent's
clipped output); such a component is mapped and the result pinned onto the box edge. Anything further outside,
non-finite, non-numeric or of the wrong shape raises ``ValueError`` (agents clip before stepping).

>>> import numpy as np
>>> bounds = np.array([[2500.0, 20000.0], [131.59, 1649.3], [8000.0, 24000.0], [490.0, 1470.0]])
>>> action_to_design(np.array([-1, 1, 0, 0], dtype=np.float32), bounds)
array([ 2500. ,  1649.3, 16000. ,   980. ])
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

#: How far outside ``[-1, 1]`` an action component may be (one float32 ulp at 1.0) before it is rejected.
ACTION_TOLERANCE: float = float(np.finfo(np.float32).eps)


def check_bounds(bounds) -> np.ndarray:
    """Validate a design box and return it as a float ``(d, 2)`` array.

    Raises ``ValueError`` unless ``bounds`` has shape ``(d, 2)``, ``d >= 1``, with finite ``lo < hi`` rows.
    """
    try:
        b = np.array(bounds, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be a numeric (d, 2) array of [lo, hi] rows, got {bounds!r}") from None
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(f"bounds must have shape (d, 2) with d >= 1, got shape {b.shape}")
    bad = ~(np.isfinite(b).all(axis=1) & (b[:, 0] < b[:, 1]))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"bounds row {i} must be finite with lo < hi, got [{b[i, 0]!r}, {b[i, 1]!r}]")
    return b


def action_space(dim: int) -> spaces.Box:
    """The action space ``Box(-1, 1, (dim,), float32)``."""
    return spaces.Box(low=-1.0, high=1.0, shape=(int(dim),), dtype=np.float32)


def _as_batch(values, dim: int, name: str, batched: bool) -> np.ndarray:
    """``values`` as a float64 array of shape ``(dim,)`` (``batched=False``) or ``(n, dim)`` (``batched=True``)."""
    arr = np.asarray(values)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a real numeric array, got dtype {arr.dtype} ({values!r})")
    want = f"(n, {dim})" if batched else f"({dim},)"
    if (batched and (arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0)) or (
        not batched and arr.shape != (dim,)
    ):
        raise ValueError(f"{name} must have shape {want}, got shape {arr.shape}")
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}{list(idx)} must be finite, got {float(arr[idx])!r}")
    return arr


def action_to_design(action, bounds, *, batched: bool = False) -> np.ndarray:
    """Map an action in ``[-1, 1]^d`` affinely onto the design box (float64).

    Parameters
    ----------
    action : array-like, shape (d,) or (n, d) when ``batched``
        Agent action(s), any real dtype (float32 from the action space).
    bounds : array-like, shape (d, 2)
        The design box ``[[lo, hi], ...]`` in physical units.
    batched : bool
        Whether ``action`` is a batch ``(n, d)``.

    Returns
    -------
    ndarray, float64, same shape as ``action``
        ``lo + (a + 1) / 2 * (hi - lo)``, pinned into ``[lo, hi]`` (only ever by float rounding: anything
        further out has raised).

    Raises
    ------
    ValueError
        Wrong shape or dtype, a non-finite component, or a component outside ``[-1, 1]`` by more than
        :data:`ACTION_TOLERANCE`.
    """
    b = check_bounds(bounds)
    a = _as_batch(action, b.shape[0], "action", batched)
    outside = np.abs(a) > 1.0 + ACTION_TOLERANCE
    if outside.any():
        idx = tuple(int(i) for i in np.argwhere(outside)[0])
        raise ValueError(
            f"action{list(idx)} = {float(a[idx])!r} is outside the action space [-1, 1] "
            f"(tolerance {ACTION_TOLERANCE:.3g}); clip actions before stepping"
        )
    lo, hi = b[:, 0], b[:, 1]
    return np.clip(lo + (a + 1.0) * 0.5 * (hi - lo), lo, hi)


def design_to_action(design, bounds, *, batched: bool = False) -> np.ndarray:
    """Inverse map: physical design(s) in the box -> action(s) in ``[-1, 1]^d`` (float64).

    Raises ``ValueError`` for a wrong shape, non-finite values or a design outside the box.
    """
    b = check_bounds(bounds)
    x = _as_batch(design, b.shape[0], "design", batched)
    lo, hi = b[:, 0], b[:, 1]
    outside = (x < lo) | (x > hi)
    if outside.any():
        idx = tuple(int(i) for i in np.argwhere(outside)[0])
        c = idx[-1]
        raise ValueError(f"design{list(idx)} = {float(x[idx])!r} is outside the design box [{lo[c]!r}, {hi[c]!r}]")
    return np.clip(2.0 * (x - lo) / (hi - lo) - 1.0, -1.0, 1.0)


__all__ = ["ACTION_TOLERANCE", "action_space", "action_to_design", "check_bounds", "design_to_action"]
