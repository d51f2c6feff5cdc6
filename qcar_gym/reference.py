"""The project's deterministic reference solver: global minimum of one objective over the design box.

Method (no randomness): evaluate a full-factorial grid of ``grid**4`` designs in normalised coordinates,
take the grid's local minima (points no worse than any of their 80 neighbours), best first, and polish the best
``starts`` of them with bounded Nelder-Mead, restarted from its own result until a restart no longer
improves by more than ``1e-14`` relative. Nelder-Mead, not a gradient method, because CF is a maximum over
samples and so only piecewise smooth. The best polished point is the answer.

The grid is what makes it global: a basin narrower than a grid cell could in principle be missed, so the
tests check the answer against an independent dense random sample and against CMA-ES / DE runs.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import minimize

SOLVER_VERSION = 1


@dataclass(frozen=True)
class ReferenceResult:
    """Result of :func:`reference_minimum`: ``x`` (physical units), ``fun``, evaluations used ``nfev``."""

    x: np.ndarray
    fun: float
    nfev: int
    starts: list = field(default_factory=list, repr=False)  # (x, fun) of every polished start

    def __post_init__(self) -> None:
        # results are memoised and shared: make the design read-only so no caller can alter the cache
        x = np.array(self.x, dtype=float)
        x.setflags(write=False)
        object.__setattr__(self, "x", x)


def _grid_local_minima(F: np.ndarray) -> np.ndarray:
    """Flat indices of grid points no worse than any neighbour (incl. diagonals), best first."""
    d = F.ndim
    pad = np.pad(F, 1, mode="constant", constant_values=np.inf)
    is_min = np.ones(F.shape, dtype=bool)
    for off in itertools.product((-1, 0, 1), repeat=d):
        if not any(off):
            continue
        sl = tuple(slice(1 + o, 1 + o + s) for o, s in zip(off, F.shape))
        is_min &= F <= pad[sl]
    idx = np.flatnonzero(is_min.ravel())
    return idx[np.argsort(F.ravel()[idx], kind="stable")]


def reference_minimum(
    f: Callable[[np.ndarray], np.ndarray],
    bounds: np.ndarray,
    *,
    grid: int = 11,
    starts: int = 4,
    maxfev: int = 3000,
    progress: Callable[[str], None] | None = None,
) -> ReferenceResult:
    """Deterministic global minimum of a batched ``f: (n, d) -> (n,)`` over the box ``bounds`` ``(d, 2)``."""
    bounds = np.asarray(bounds, dtype=float)
    d = bounds.shape[0]
    lo, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]

    def to_x(u: np.ndarray) -> np.ndarray:
        # Normalised -> physical; pinned into the box so rounding never leaves it.
        return np.clip(lo + np.asarray(u) * span, bounds[:, 0], bounds[:, 1])

    axes = np.linspace(0.0, 1.0, grid)
    U = np.stack(np.meshgrid(*([axes] * d), indexing="ij"), axis=-1).reshape(-1, d)
    F = np.asarray(f(to_x(U)), dtype=float)
    nfev = U.shape[0]
    minima = _grid_local_minima(F.reshape((grid,) * d))[:starts]

    def f1(u: np.ndarray) -> float:
        return float(f(to_x(u)[None, :])[0])

    polished = []
    step = 1.0 / (grid - 1)
    for i, k in enumerate(minima):
        u, fu = U[k].copy(), float(F[k])
        scale = step
        for _ in range(8):
            simplex = np.vstack([u] + [np.clip(u + scale * e * (1 if u[j] < 0.5 else -1), 0, 1)
                                       for j, e in enumerate(np.eye(d))])
            res = minimize(
                f1, u, method="Nelder-Mead", bounds=[(0.0, 1.0)] * d,
                options=dict(initial_simplex=simplex, xatol=1e-12, fatol=0.0, maxfev=maxfev),
            )
            nfev += res.nfev
            improved = fu - res.fun > 1e-14 * abs(fu)
            if res.fun < fu:
                u, fu = np.clip(res.x, 0, 1), float(res.fun)
            if not improved:
                break
            scale = max(scale * 0.1, 1e-6)
        polished.append((to_x(u), fu))
        if progress is not None:
            progress(f"start {i + 1}/{len(minima)}: f = {fu:.10g}")
    x, fun = min(polished, key=lambda p: p[1])
    return ReferenceResult(x=x, fun=fun, nfev=nfev, starts=polished)
