"""A toy design problem written to the Problem contract from outside the package: the proof that a problem of one's
own reaches every layer (the envs, the optimisers, ``qcar bench``, the report, datasets, ``qcar evaluate``) with
no change to the project. Registered by the contract test with
``qcar_gym.register_problem("toy", "tests.support.toy_problem:make_toy")``.

Designs ``(a, b)`` in ``[0, 1] x [0, 2]``; one condition ``c`` in ``[0, 1]``; metrics

    ``dist = (a - c)^2 + (b - 1)^2``,   ``size = a + b``,   constraint ``budget = a + b - limit <= 0``.

Its reference optima are analytic, so the tests can check the solver's answer: ``dist`` is minimised at
``(c, 1)`` (value 0) when ``c + 1 <= limit``, else at the projection of ``(c, 1)`` onto ``a + b = limit``;
``size`` at ``(0, 0)`` (value 0).
"""

from __future__ import annotations

import numpy as np

from qcar_gym.problems import ConditionSpace, Problem
from qcar_gym.references.solver import constrained_metric_minimum


class ToyProblem(Problem):
    """See the module docstring."""

    name = "toy"
    design_names = ("a", "b")
    design_units = ("m", "m")
    metric_names = ("dist", "size")
    objective_names = ("dist", "size")
    constraint_names = ("budget",)
    units = {"dist": "m^2", "size": "m", "budget": "m"}
    aliases = {"distance": "dist"}
    condition_space = ConditionSpace("toy", ("c",), ((0.0, 1.0),), ("m",))

    def __init__(self, c: float = 0.25, limit: float = 1.5):
        self.c, self.limit = float(c), float(limit)

    @property
    def bounds(self) -> np.ndarray:
        return np.array([[0.0, 1.0], [0.0, 2.0]])

    @property
    def conditions(self) -> dict:
        return {"c": self.c}

    def _with_conditions(self, conditions):
        return ToyProblem(c=float(conditions["c"]), limit=self.limit)

    def _evaluate(self, X, conditions, names):
        c = self.c if conditions is None else conditions["c"]
        a, b = X[:, 0], X[:, 1]
        return {"dist": (a - c) ** 2 + (b - 1.0) ** 2, "size": a + b, "budget": a + b - self.limit}

    def _solve_reference(self, objective):
        return constrained_metric_minimum(lambda X: self.values(X), objective, self.constraint_names, self.bounds)

    def _fingerprint_payload(self) -> dict:
        return {"problem": "toy", "c": self.c, "limit": self.limit}

    def to_config(self) -> dict:
        return {"c": self.c, "limit": self.limit}

    def exact_optimum(self, objective: str) -> tuple[np.ndarray, float]:
        """The analytic optimum ``(x, f)`` of an objective (module docstring)."""
        if objective == "size":
            return np.zeros(2), 0.0
        if self.c + 1.0 <= self.limit:
            return np.array([self.c, 1.0]), 0.0
        shift = (self.c + 1.0 - self.limit) / 2.0  # project (c, 1) onto a + b = limit
        x = np.array([self.c - shift, 1.0 - shift])
        return x, float(2 * shift**2)


def make_toy(c: float = 0.25, limit: float = 1.5) -> ToyProblem:
    """The toy problem at condition ``c`` [m] with the constraint's ``limit`` [m]."""
    for name, v in (("c", c), ("limit", limit)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    if not 0.0 <= c <= 1.0:
        raise ValueError(f"c must be in [0, 1] m, got {c!r}")
    return ToyProblem(c, limit)
