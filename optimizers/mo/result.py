"""Result, history and the evaluation wrapper of a multi-objective run."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from qcar_gym.references.pareto import nondominated_mask

from ..budget import BudgetExhausted, OutsideBoxError


@dataclass(frozen=True)
class MOHistory:
    """Every evaluation of a multi-objective run, in order.

    Attributes
    ----------
    X : ndarray (nfev, d)
        Evaluated designs (physical units).
    F : ndarray (nfev, k)
        Their objective vectors.
    violation : ndarray (nfev,)
        Total constraint violation ``sum_j max(g_j, 0)`` (zeros when unconstrained).
    """

    X: np.ndarray
    F: np.ndarray
    violation: np.ndarray

    def __len__(self) -> int:
        return int(self.F.shape[0])


@dataclass(frozen=True)
class MOResult:
    """Outcome of :func:`optimizers.mo.minimize_mo`.

    Attributes
    ----------
    X : ndarray (m, d)
        Designs of the non-dominated set among the feasible evaluations (all evaluations when unconstrained;
        empty when none was feasible), in evaluation order.
    F : ndarray (m, k)
        Their objective vectors.
    nfev : int
        Evaluations spent (never more than the budget).
    history : MOHistory
        Every evaluation.
    message, name : str
        Why the run stopped; the method's name.
    seed : int or numpy.random.Generator
        The seed as passed.
    """

    X: np.ndarray
    F: np.ndarray
    nfev: int
    history: MOHistory
    message: str
    name: str
    seed: object


def nondominated_feasible(history: MOHistory) -> np.ndarray:
    """Indices (in evaluation order) of the non-dominated feasible evaluations of a history."""
    idx = np.flatnonzero(history.violation <= 0.0)
    if idx.size == 0:
        return idx
    return idx[nondominated_mask(history.F[idx])]


class MOBudgetedObjective:
    """Budget-, box- and history-keeping view of ``F(X) -> (n, k)`` and optional ``g(X) -> (n, m)``.

    Like :class:`optimizers.BudgetedObjective`: a batch that would overrun the budget is cut (its first
    ``remaining`` rows are evaluated and recorded), then :class:`~optimizers.BudgetExhausted` is raised; a design
    outside the box raises :class:`~optimizers.OutsideBoxError`. Returns ``(F, G)`` (``G`` ``None`` when
    unconstrained).
    """

    def __init__(self, F: Callable, bounds: np.ndarray, budget: int, constraints: Callable | None = None):
        self._F, self._g = F, constraints
        self.bounds, self.budget = bounds, int(budget)
        self._X: list[np.ndarray] = []
        self._Fs: list[np.ndarray] = []
        self._V: list[np.ndarray] = []
        self.nfev = 0
        self.n_obj: int | None = None
        self.stop_reason: str | None = None

    @property
    def remaining(self) -> int:
        return self.budget - self.nfev

    def __call__(self, X):
        if self.remaining <= 0:
            self.stop_reason = "budget exhausted"
            raise BudgetExhausted(self.stop_reason)
        X = np.asarray(X, dtype=float)
        d = self.bounds.shape[0]
        if X.ndim != 2 or X.shape[1] != d:
            raise OutsideBoxError(f"optimiser asked for a batch of shape {X.shape}; expected (n, {d})")
        cut = X.shape[0] > self.remaining
        X = X[: self.remaining].copy()
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        ok = np.isfinite(X) & (X >= lo) & (X <= hi)
        if not np.all(ok):
            r, c = np.argwhere(~ok)[0]
            raise OutsideBoxError(f"optimiser asked to evaluate x[{c}]={float(X[r, c])!r} outside the box "
                                  f"[{float(lo[c])!r}, {float(hi[c])!r}]")
        FX = np.asarray(self._F(X), dtype=float)
        if FX.ndim != 2 or FX.shape[0] != X.shape[0] or (self.n_obj is not None and FX.shape[1] != self.n_obj):
            raise ValueError(f"objectives returned shape {FX.shape} for a batch of {X.shape[0]}; allowed: "
                             f"({X.shape[0]}, k) with the same k every call")
        if not np.all(np.isfinite(FX)):
            raise ValueError("objectives returned a non-finite value; allowed: finite values")
        self.n_obj = FX.shape[1]
        G = None
        if self._g is not None:
            G = np.asarray(self._g(X), dtype=float)
            if G.ndim != 2 or G.shape[0] != X.shape[0] or not np.all(np.isfinite(G)):
                raise ValueError(f"constraints returned shape {G.shape} or non-finite values; allowed: "
                                 f"({X.shape[0]}, m) finite")
            V = np.maximum(G, 0.0).sum(axis=1)
        else:
            V = np.zeros(X.shape[0])
        self._X.append(X)
        self._Fs.append(FX)
        self._V.append(V)
        self.nfev += X.shape[0]
        if cut or self.remaining == 0:
            self.stop_reason = "budget exhausted"
        if cut:
            raise BudgetExhausted(self.stop_reason)
        return FX, G

    def history(self) -> MOHistory:
        d = self.bounds.shape[0]
        k = self.n_obj or 0
        return MOHistory(X=np.concatenate(self._X) if self._X else np.empty((0, d)),
                         F=np.concatenate(self._Fs) if self._Fs else np.empty((0, k)),
                         violation=np.concatenate(self._V) if self._V else np.empty(0))
