"""What a problem hands out: batched, picklable objective and constraint callables, and the rows the benchmark
report's design tables are built from."""

from __future__ import annotations

import numpy as np


class ReportEntry:
    """One problem of a sweep as the report's design tables see it: its ``label``, the ``problem``, the canonical
    ``objective`` and ``best``: ``{optimiser label: (method, runs, x)}``, each optimiser's best design over its
    runs (``x`` ``None`` when none of its runs found a feasible design)."""

    __slots__ = ("label", "problem", "objective", "best")

    def __init__(self, label: str, problem, objective: str, best: dict):
        self.label, self.problem, self.objective, self.best = label, problem, objective, best


class ProblemObjective:
    """Batched ``f(X, conditions=None) -> (n,)``: one metric of a problem. A small object rather than a closure
    so that it (and what holds it) pickles, for process pools and ``SubprocVecEnv``."""

    def __init__(self, problem, metric: str):
        self.problem, self.metric = problem, metric

    def __call__(self, X, conditions: dict | None = None) -> np.ndarray:
        return self.problem.values(X, conditions, (self.metric,))[self.metric].copy()

    def __repr__(self) -> str:
        return f"ProblemObjective({self.problem.name!r}, {self.metric!r}, fingerprint={self.problem.fingerprint()!r})"


class ProblemColumns:
    """Batched ``F(X, conditions=None) -> (n, k)``: metrics or constraints of a problem as columns (picklable)."""

    def __init__(self, problem, keys: tuple[str, ...]):
        self.problem, self.keys = problem, tuple(keys)

    def __call__(self, X, conditions: dict | None = None) -> np.ndarray:
        v = self.problem.values(X, conditions, self.keys)
        return np.column_stack([v[k] for k in self.keys])

    def __repr__(self) -> str:
        return f"ProblemColumns({self.problem.name!r}, {self.keys!r})"


def same_batch(last: tuple, X: np.ndarray, rows: dict | None) -> bool:
    """Whether ``X`` and per-row ``rows`` are the batch of ``last`` (a problem's kept ``(X, rows, ...)``)."""
    lx, lrows = last[0], last[1]
    if lx.shape != X.shape or not np.array_equal(lx, X):
        return False
    if lrows is None or rows is None:
        return lrows is None and rows is None
    return lrows.keys() == rows.keys() and all(np.array_equal(lrows[k], rows[k]) for k in rows)




__all__ = ["ProblemColumns", "ProblemObjective", "ReportEntry", "same_batch"]
