"""The one evaluation wrapper every method goes through: budget, box, constraints, history, progress.

No optimiser calls the user's objective directly. :class:`BudgetedObjective` counts evaluations, evaluates
only the first rows of a batch that would overrun the budget (a partial last population is cut, never
evaluated beyond), refuses any design outside the box, records every evaluation in order, and calls the
optional progress callback after each batch. With constraints ``g``, ONE evaluation is ``f`` and ``g`` on the
same batch (both called here, once each); the best design is kept by Deb's rule
(:mod:`optimizers.feasibility`). The user's functions get a read-only copy of the batch, so a function that
writes into its input cannot change the recorded designs (it gets numpy's "read-only" error instead).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .feasibility import total_violation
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
    best_violation : float
        Total constraint violation of ``best_x`` (0 when it is feasible, always 0 unconstrained). With
        constraints ``best_f`` is the best FEASIBLE value (``inf`` before the first feasible evaluation) and
        ``best_x`` the design ``res.x`` would be now (the least violating one while none is feasible).
    batch_violation : ndarray (m,)
        Total violations of the batch just evaluated (zeros unconstrained).
    """

    nfev: int
    budget: int
    best_f: float
    best_x: np.ndarray
    batch_f: np.ndarray
    best_violation: float = 0.0
    batch_violation: np.ndarray | None = None

    @property
    def feasible(self) -> bool:
        """Whether ``best_x`` is feasible."""
        return self.best_violation <= 0.0


@dataclass(frozen=True)
class Evaluation:
    """One evaluated batch: ``f (m,)``, constraint values ``g (m, k)`` (``k = 0`` unconstrained) and the
    total violations ``violation (m,)``."""

    f: np.ndarray
    g: np.ndarray
    violation: np.ndarray


Callback = Callable[[Progress], bool | None]


def _real(values, what: str) -> np.ndarray:
    """``values`` as a float array; complex ones (whose imaginary part a cast would drop) raise ``ValueError``."""
    raw = np.asarray(values)
    if np.iscomplexobj(raw):
        raise ValueError(f"{what} returned complex values (dtype {raw.dtype}); allowed: real numbers (take the "
                         f"real part or the modulus yourself if that is what you mean)")
    try:
        return np.array(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} returned values that are not numbers ({exc}); allowed: real numbers") from None


class BudgetedObjective:
    """Budget-, box-, constraint- and history-keeping view of a batched objective ``f: (n, d) -> (n,)``.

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
    constraints : callable, optional
        ``g(X) -> (n, k)``, ``g <= 0`` feasible, finite values, the same ``k >= 1`` on every call.

    Attributes
    ----------
    best_f, best_x, best_violation
        The best evaluation so far by Deb's rule: with constraints ``best_f`` is the objective value of
        ``best_x`` (which is the least violating design while none is feasible; see :attr:`best_feasible_f`).
    """

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], bounds: np.ndarray, budget: int,
                 callback: Callback | None = None, constraints: Callable[[np.ndarray], np.ndarray] | None = None):
        self._f = f
        self._g = constraints
        self.bounds = bounds
        self.budget = int(budget)
        self._callback = callback
        self._X: list[np.ndarray] = []
        self._F: list[np.ndarray] = []
        self._G: list[np.ndarray] = []
        self._V: list[np.ndarray] = []
        self.n_constraints: int = 0 if constraints is None else -1  # -1: not known before the first call
        self.nfev = 0
        self.best_f = np.inf
        self.best_x: np.ndarray | None = None
        self.best_violation = np.inf
        self.stop_reason: str | None = None

    @property
    def constrained(self) -> bool:
        """Whether constraints were given."""
        return self._g is not None

    @property
    def best_feasible_f(self) -> float:
        """Best feasible value so far (``inf`` before the first feasible evaluation)."""
        return self.best_f if self.best_violation <= 0.0 else np.inf

    @property
    def remaining(self) -> int:
        """Evaluations left."""
        return self.budget - self.nfev

    def __call__(self, X) -> np.ndarray:
        """Evaluate a batch ``X (n, d)``; return ``f`` of the rows actually evaluated.

        When fewer than ``n`` evaluations are left, only the first ``remaining`` rows are evaluated and
        recorded, then :class:`BudgetExhausted` is raised. A call with no budget left raises at once.
        With constraints, ``g`` is evaluated too (see :meth:`evaluate` to get it).
        """
        return self.evaluate(X).f

    def evaluate(self, X) -> Evaluation:
        """Like :meth:`__call__` but return the whole :class:`Evaluation` (``f``, ``g``, ``violation``)."""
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
        ev = self._evaluate(X)
        self._record(X, ev)
        if cut or self.remaining == 0:
            self.stop_reason = "budget exhausted"
        if self._callback is not None and self._callback(
                Progress(self.nfev, self.budget, self.best_feasible_f if self.constrained else self.best_f,
                         self.best_x.copy(), ev.f.copy(), float(self.best_violation),
                         ev.violation.copy())) is True:
            self.stop_reason = "stopped by callback"
        if cut or (self.stop_reason is not None and self.stop_reason != "budget exhausted"):
            raise BudgetExhausted(self.stop_reason)
        return ev

    def _check_inside(self, X: np.ndarray) -> None:
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        ok = np.isfinite(X) & (X >= lo) & (X <= hi)
        if not np.all(ok):
            r, c = np.argwhere(~ok)[0]
            raise OutsideBoxError(
                f"optimiser asked to evaluate x[{c}]={float(X[r, c])!r} outside the box "
                f"[{float(lo[c])!r}, {float(hi[c])!r}]")

    @staticmethod
    def _read_only(X: np.ndarray) -> np.ndarray:
        view = X.copy()
        view.flags.writeable = False
        return view

    def _evaluate(self, X: np.ndarray) -> Evaluation:
        m = X.shape[0]
        fX = _real(self._f(self._read_only(X)), "objective")
        if fX.shape != (m,):
            raise ValueError(f"objective returned shape {fX.shape} for a batch of {m}; allowed: ({m},)")
        if not np.all(np.isfinite(fX)):
            i = int(np.flatnonzero(~np.isfinite(fX))[0])
            raise ValueError(f"objective returned f={float(fX[i])!r} at x={X[i].tolist()}; allowed: finite values")
        if self._g is None:
            return Evaluation(fX, np.zeros((m, 0)), np.zeros(m))
        G = _real(self._g(self._read_only(X)), "constraints")
        k = self.n_constraints
        if G.ndim != 2 or G.shape[0] != m or G.shape[1] < 1 or (k > 0 and G.shape[1] != k):
            want = f"({m}, {k})" if k > 0 else f"({m}, k) with k >= 1"
            raise ValueError(f"constraints returned shape {G.shape} for a batch of {m}; allowed: {want}")
        if not np.all(np.isfinite(G)):
            i, j = np.argwhere(~np.isfinite(G))[0]
            raise ValueError(f"constraints returned g[{int(j)}]={float(G[i, j])!r} at x={X[i].tolist()}; "
                             f"allowed: finite values (<= 0 feasible)")
        self.n_constraints = G.shape[1]
        return Evaluation(fX, G, total_violation(G))

    def _record(self, X: np.ndarray, ev: Evaluation) -> None:
        self._X.append(X)
        self._F.append(ev.f)
        self._G.append(ev.g)
        self._V.append(ev.violation)
        self.nfev += X.shape[0]
        fX, v = ev.f, ev.violation
        if not self.constrained:
            i = int(np.argmin(fX))
            if fX[i] < self.best_f:
                self.best_f, self.best_violation = float(fX[i]), 0.0
                self.best_x = X[i].copy()
            return
        feasible = v <= 0.0
        if feasible.any():  # Deb: feasible beats infeasible; among feasible smaller f (first reaching it)
            i = int(np.flatnonzero(feasible)[np.argmin(fX[feasible])])
            if self.best_violation > 0.0 or fX[i] < self.best_f:
                self.best_f, self.best_violation, self.best_x = float(fX[i]), 0.0, X[i].copy()
        elif self.best_violation > 0.0:  # none feasible yet: smaller total violation
            i = int(np.argmin(v))
            if v[i] < self.best_violation:
                self.best_f, self.best_violation, self.best_x = float(fX[i]), float(v[i]), X[i].copy()

    def history(self) -> History:
        """The recorded evaluations as a :class:`~optimizers.result.History`."""
        d = self.bounds.shape[0]
        k = max(self.n_constraints, 0)
        X = np.concatenate(self._X) if self._X else np.empty((0, d))
        f = np.concatenate(self._F) if self._F else np.empty(0)
        G = np.concatenate(self._G) if self._G else np.empty((0, k))
        v = np.concatenate(self._V) if self._V else np.empty(0)
        if not self.constrained:
            best = np.minimum.accumulate(f) if f.size else f.copy()
        else:
            best = np.minimum.accumulate(np.where(v <= 0.0, f, np.inf)) if f.size else f.copy()
        return History(X=X, f=f, best=best, violation=v, g=G)
