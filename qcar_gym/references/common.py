"""What the reference solvers share: the result type, the normalised full-factorial grid and its local minima.

Designs are handled in normalised coordinates ``u`` in ``[0, 1]^d`` of the box (:class:`Box`); a grid has
``grid`` points per axis, the last coordinate varying fastest (:func:`unit_grid`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

#: What an evaluator returns: ``{metric name: (n,) values}``.
Metrics = Mapping[str, np.ndarray]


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


def grid_local_minima(F: np.ndarray) -> np.ndarray:
    """Flat indices of the points of a grid of values ``F`` (``d`` axes, any sizes) no worse than any neighbour
    (diagonals included), best first."""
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


@dataclass(frozen=True)
class GridValues:
    """The solver's grid: normalised points ``U`` ``(grid**d, d)``, every metric on them, evaluations used."""

    grid: int
    U: np.ndarray
    metrics: Metrics
    nfev: int


def unit_grid(d: int, grid: int) -> np.ndarray:
    """The solvers' full-factorial grid: ``grid**d`` points ``(grid**d, d)`` of the unit cube, ``grid`` per axis
    (``np.linspace(0, 1, grid)``), the last coordinate varying fastest."""
    axes = np.linspace(0.0, 1.0, grid)
    return np.stack(np.meshgrid(*([axes] * d), indexing="ij"), axis=-1).reshape(-1, d)


def unit_to_box(u: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Normalised designs ``u`` (in ``[0, 1]^d``) -> physical designs in the box ``bounds`` ``(d, 2)`` (an
    array), pinned into the box so rounding never leaves it."""
    return np.clip(bounds[:, 0] + np.asarray(u) * (bounds[:, 1] - bounds[:, 0]), bounds[:, 0], bounds[:, 1])


class Box:
    """A design box ``bounds`` ``(d, 2)`` (checked: upper > lower) and its normalised coordinates.

    Raises ``ValueError`` for a malformed box."""

    def __init__(self, bounds: np.ndarray):
        self.bounds = np.asarray(bounds, dtype=float)
        if self.bounds.ndim != 2 or self.bounds.shape[1] != 2 or not np.all(self.bounds[:, 1] > self.bounds[:, 0]):
            raise ValueError(f"bounds must be (d, 2) with upper > lower, got {self.bounds.tolist()}")
        self.lo = self.bounds[:, 0]
        self.span = self.bounds[:, 1] - self.bounds[:, 0]

    def to_x(self, u: np.ndarray) -> np.ndarray:
        """Physical designs of normalised ``u`` (:func:`unit_to_box`)."""
        return unit_to_box(u, self.bounds)

    def to_u(self, x: np.ndarray) -> np.ndarray:
        """Normalised coordinates of physical designs ``x``, clipped to ``[0, 1]``."""
        return np.clip((np.asarray(x, dtype=float) - self.lo) / self.span, 0.0, 1.0)


def grid_values(metrics_fn: Callable[[np.ndarray], Metrics], bounds: np.ndarray, grid: int = 11) -> GridValues:
    """Evaluate every metric of ``metrics_fn`` on the solver's full-factorial grid, once."""
    box = Box(bounds)
    if not (isinstance(grid, int) and grid >= 2):
        raise ValueError(f"grid must be an integer >= 2, got {grid!r}")
    U = unit_grid(box.bounds.shape[0], grid)
    M = {k: np.asarray(v, dtype=float) for k, v in metrics_fn(box.to_x(U)).items()}
    return GridValues(grid=grid, U=U, metrics=M, nfev=U.shape[0])



__all__ = ["Box", "GridValues", "Metrics", "ReferenceResult", "grid_local_minima", "grid_values", "unit_grid",
           "unit_to_box"]
