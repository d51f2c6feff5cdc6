"""Result and history of an optimiser run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class History:
    """Every evaluation of a run, in the order it happened.

    Attributes
    ----------
    X : ndarray (nfev, d)
        The evaluated designs (physical units).
    f : ndarray (nfev,)
        Their objective values.
    best : ndarray (nfev,)
        Best-so-far value after each evaluation (``numpy.minimum.accumulate(f)``).
    """

    X: np.ndarray
    f: np.ndarray
    best: np.ndarray

    def __len__(self) -> int:
        return int(self.f.shape[0])


@dataclass(frozen=True)
class OptimizeResult:
    """Outcome of :func:`optimizers.minimize`.

    Attributes
    ----------
    x : ndarray (d,)
        Best design evaluated (the first one reaching the lowest ``f``).
    fun : float
        Its objective value.
    nfev : int
        Number of evaluations spent (never more than the budget).
    history : History
        Every evaluation in order.
    message : str
        Why the run stopped.
    name : str
        Registered method name.
    seed : int or numpy.random.Generator
        The seed as passed to :func:`optimizers.minimize`.
    """

    x: np.ndarray
    fun: float
    nfev: int
    history: History
    message: str
    name: str
    seed: object
