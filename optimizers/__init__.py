"""Optimisers behind one protocol: ``optimizers.minimize(name, f, bounds, budget=..., seed=...)``.

>>> import numpy as np, optimizers
>>> res = optimizers.minimize("cmaes", lambda X: ((X - 1.0) ** 2).sum(axis=1), [[-5, 5]] * 2,
...                           budget=200, seed=0)
>>> res.nfev, bool(res.fun < 1e-3)
(200, True)

With constraints ``g(X) -> (n, k)`` (``<= 0`` feasible), ``res.x`` is the best feasible design:

>>> res = optimizers.minimize("de", lambda X: ((X - 1.0) ** 2).sum(axis=1), [[-5, 5]] * 2, budget=1000,
...                           seed=0, constraints=lambda X: (X.sum(axis=1) - 1.0)[:, None])
>>> bool(res.feasible), bool(abs(res.fun - 0.5) < 1e-2)
(True, True)
"""

from . import cmaes, de, ga, multistart, random_search, rl  # noqa: F401  (register the methods)
from .api import minimize
from .base import Optimizer
from .budget import BudgetedObjective, BudgetExhausted, Evaluation, OutsideBoxError, Progress
from .env_objective import env_objective
from .registry import available, constrained_methods, constraint_handling, get_optimizer, register
from .result import History, OptimizeResult

__all__ = ["BudgetExhausted", "BudgetedObjective", "Evaluation", "History", "OptimizeResult", "Optimizer",
           "OutsideBoxError", "Progress", "available", "constrained_methods", "constraint_handling", "env_objective", "get_optimizer", "minimize", "register"]
