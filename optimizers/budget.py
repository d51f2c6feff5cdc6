"""The one evaluation wrapper every method goes through: budget, box, history, progress.

No optimiser calls the user's objective directly. :class:`BudgetedObjective` counts evaluations, evaluates
only the first rows of a batch that would overrun the budget (a partial last population is cut, never
evaluated beyond), refuses any design outside the box, records every evaluation in order, and calls the
optional progress callback after each batch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .result import History


class BudgetExhausted(Exception):
    """Raised by :class:`BudgetedObjective` when no evaluation is left (or a callback asked to stop).

    Methods whose loop is owned by a library (scipy's DE, SB3) let it propagate out of that library;
    :func:`optimizers.minimize` catches it and builds the result from the recorded history.
    """

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class OutsideBoxError(RuntimeError):
    """An optimiser asked to evaluate a design outside the box (a bug in that optimiser)."""


@dataclass(frozen=True)
class Progress:
    """What a progress callback receives after each evaluated batch.

    Attributes
    ----------
    nfev, budget : int
        Evaluations spent so far and the total allowed.
    best_f : float
        Best value so far.
    best_x : ndarray (d,)
        Design of ``best_f``.
    batch_f : ndarray (m,)
        Values of the batch just evaluated.
    """

    nfev: int
    budget: int
    best_f: float
    best_x: np.ndarray
    batch_f: np.ndarray


Callback = Callable[[Progress], bool | None]


class BudgetedObjective:
    """Budget-, box- and history-keeping view of a batched objective ``f: (n, d) -> (n,)``.

    Parameters
    ----------
    f : callable
        The user's objective.
    bounds : ndarray (d, 2)
        Validated box.
    budget : int
        Maximum number of evaluations.
    callback : callable, optional
        ``callback(Progress)`` after each batch; returning ``True`` stops the run.
    """

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], bounds: np.ndarray, budget: int,
                 callback: Callback | None = None):
        self._f = f
        self.bounds = bounds
        self.budget = int(budget)
        self._callback = callback
        self._X: list[np.ndarray] = []
        self._F: list[np.ndarray] = []
        self.nfev = 0
        self.best_f = np.inf
        self.best_x: np.ndarray | None = None
        self.stop_reason: str | None = None

    @property
    def remaining(self) -> int:
        """Evaluations left."""
        return self.budget - self.nfev

    def __call__(self, X) -> np.ndarray:
        """Evaluate a batch ``X (n, d)``; return ``f`` of the rows actually evaluated.

        When fewer than ``n`` evaluations are left, only the first ``remaining`` rows are evaluated and
        recorded, then :class:`BudgetExhausted` is raised. A call with no budget left raises at once.
        """
        if self.stop_reason is not None:
            raise BudgetExhausted(self.stop_reason)
        X = np.asarray(X, dtype=float)
        d = self.bounds.shape[0]
        if X.ndim != 2 or X.shape[1] != d:
            raise OutsideBoxError(f"optimiser asked for a batch of shape {X.shape}; expected (n, {d})")
        if self.remaining <= 0:
            self.stop_reason = "budget exhausted"
            raise BudgetExhausted(self.stop_reason)
        cut = X.shape[0] > self.remaining
        X = X[: self.remaining].copy()
        self._check_inside(X)
        fX = self._evaluate(X)
        self._record(X, fX)
        if cut or self.remaining == 0:
            self.stop_reason = "budget exhausted"
        if self._callback is not None and self._callback(
                Progress(self.nfev, self.budget, self.best_f, self.best_x.copy(), fX.copy())) is True:
            self.stop_reason = "stopped by callback"
        if cut or (self.stop_reason is not None and self.stop_reason != "budget exhausted"):
            raise BudgetExhausted(self.stop_reason)
        return fX

    def _check_inside(self, X: np.ndarray) -> None:
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        ok = np.isfinite(X) & (X >= lo) & (X <= hi)
        if not np.all(ok):
            r, c = np.argwhere(~ok)[0]
            raise OutsideBoxError(
                f"optimiser asked to evaluate x[{c}]={float(X[r, c])!r} outside the box "
                f"[{float(lo[c])!r}, {float(hi[c])!r}]")

    def _evaluate(self, X: np.ndarray) -> np.ndarray:
        fX = np.asarray(self._f(X), dtype=float)
        if fX.shape != (X.shape[0],):
            raise ValueError(f"objective returned shape {fX.shape} for a batch of {X.shape[0]}; "
                             f"allowed: ({X.shape[0]},)")
        if not np.all(np.isfinite(fX)):
            i = int(np.flatnonzero(~np.isfinite(fX))[0])
            raise ValueError(f"objective returned f={fX[i]!r} at x={X[i].tolist()}; allowed: finite values")
        return fX

    def _record(self, X: np.ndarray, fX: np.ndarray) -> None:
        self._X.append(X)
        self._F.append(fX)
        self.nfev += X.shape[0]
        i = int(np.argmin(fX))
        if fX[i] < self.best_f:
            self.best_f = float(fX[i])
            self.best_x = X[i].copy()

    def history(self) -> History:
        """The recorded evaluations as a :class:`~optimizers.result.History`."""
        d = self.bounds.shape[0]
        X = np.concatenate(self._X) if self._X else np.empty((0, d))
        f = np.concatenate(self._F) if self._F else np.empty(0)
        return History(X=X, f=f, best=np.minimum.accumulate(f) if f.size else f.copy())
