"""Multi-objective methods behind one protocol: ``optimizers.mo.minimize_mo(name, F, bounds, budget=, seed=)``.

``F(X) -> (n, k)`` is a batched vector objective over a box; every method spends exactly the budget (unless it
stops by its own criteria first), never evaluates outside the box, draws every random choice from ``seed``, and
returns the non-dominated set of its (feasible) evaluations and every evaluation.

========== ===================================================================================================
name       method
========== ===================================================================================================
random     uniform random search (the floor)
nsga2      pymoo's NSGA-II (Deb et al. 2002) through its ask/tell interface (extra ``mo``)
comocma    COMO-CMA-ES (Touré et al. 2019, ``comocma``, extra ``mo``), all kernels asked per iteration
weighted   the paper's global criterion: single-objective CMA-ES runs (``optimizers.minimize``) for the ideal
           point, then on weighted normalised sums of squared distances to it, sharing the budget
========== ===================================================================================================

>>> import numpy as np
>>> from optimizers.mo import minimize_mo
>>> F = lambda X: np.column_stack([X[:, 0], 1 - np.sqrt(X[:, 0]) + X[:, 1]])
>>> res = minimize_mo("random", F, [[0, 1], [0, 1]], budget=300, seed=0)
>>> res.nfev, res.history.F.shape
(300, (300, 2))
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ..box import as_bounds
from ..budget import BudgetExhausted
from ..checks import is_int
from ..seeding import as_generator
from . import methods
from .result import MOBudgetedObjective, MOHistory, MOResult, nondominated_feasible

#: name -> (options class, run function, supports the problem's constraints)
_METHODS = {
    "random": (methods.RandomOptions, methods.run_random, True),
    "nsga2": (methods.NSGA2Options, methods.run_nsga2, True),
    "comocma": (methods.COMOOptions, methods.run_comocma, False),
    "weighted": (methods.WeightedOptions, methods.run_weighted, False),
}


#: Optional packages each method imports (an extra of the package: ``mo``).
_REQUIRES = {"random": (), "nsga2": ("pymoo",), "comocma": ("comocma",), "weighted": ()}


def required_modules(name: str) -> tuple[str, ...]:
    """The optional packages method ``name`` imports when it runs."""
    if name not in _METHODS:
        raise ValueError(f"unknown multi-objective method {name!r}; available: {list(available_mo())}")
    return _REQUIRES[name]


def check_options(name: str, options: dict):
    """The method's options dataclass built from ``options`` (``ValueError`` for an unknown method, an unknown
    option or a bad value, naming it)."""
    if name not in _METHODS:
        raise ValueError(f"unknown multi-objective method {name!r}; available: {list(available_mo())}")
    opt_cls = _METHODS[name][0]
    allowed = [f.name for f in dataclasses.fields(opt_cls)]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for method {name!r}; allowed: {allowed}")
    if "reference_point" in options and options["reference_point"] is not None:
        options = {**options, "reference_point": tuple(options["reference_point"])}
    return opt_cls(**options)


def available_mo() -> tuple[str, ...]:
    """Names of the multi-objective methods."""
    return tuple(sorted(_METHODS))


def constrained_mo() -> tuple[str, ...]:
    """Names of the multi-objective methods that take ``constraints=``."""
    return tuple(sorted(n for n, m in _METHODS.items() if m[2]))


def minimize_mo(name: str, F: Callable[[np.ndarray], np.ndarray], bounds, *, budget: int, seed,
                constraints: Callable[[np.ndarray], np.ndarray] | None = None, **options) -> MOResult:
    """Approximate the Pareto front of ``F(X) -> (n, k)`` over a box with a multi-objective method.

    Parameters
    ----------
    name : str
        One of :func:`available_mo`.
    F : callable
        Batched objectives ``(n, d) -> (n, k)``, all minimised, finite.
    bounds : array_like (d, 2)
        The box.
    budget : int
        Evaluations allowed (``>= 1``), never exceeded.
    seed : int or numpy.random.Generator
        The only source of randomness.
    constraints : callable, optional
        ``g(X) -> (n, m)``, ``g <= 0`` feasible (``random`` and ``nsga2`` only; the others raise ``ValueError``).
    **options
        The method's options (its options dataclass in :mod:`optimizers.mo.methods`); unknown ones raise.

    Returns
    -------
    MOResult
        ``X, F`` (non-dominated feasible set), ``history`` (``X, F, violation``), ``nfev``, ``message``.
    """
    opts = check_options(name, options)
    _, run, constrained = _METHODS[name]
    box = as_bounds(bounds)
    if not callable(F):
        raise ValueError(f"F={F!r} is not callable; allowed: a function (n, d) -> (n, k)")
    if constraints is not None and not callable(constraints):
        raise ValueError(f"constraints={constraints!r}; allowed: None or a function (n, d) -> (n, m)")
    if constraints is not None and not constrained:
        raise ValueError(f"method {name!r} does not handle constraints; allowed with constraints: "
                         f"{list(constrained_mo())}")
    if not is_int(budget) or budget < 1:
        raise ValueError(f"budget={budget!r}; allowed: an int >= 1")
    rng = as_generator(seed)
    objective = MOBudgetedObjective(F, box, int(budget), constraints)
    try:
        returned = run(objective, box, rng, opts)
        message = objective.stop_reason or returned or "method stopped before the budget"
    except BudgetExhausted as stop:
        message = stop.reason
    if objective.nfev == 0:
        raise RuntimeError(f"method {name!r} stopped without evaluating anything")
    history = objective.history()
    idx = nondominated_feasible(history)
    return MOResult(X=history.X[idx], F=history.F[idx], nfev=objective.nfev, history=history, message=message,
                    name=name, seed=seed)


__all__ = ["MOHistory", "MOResult", "available_mo", "check_options", "constrained_mo", "minimize_mo", "required_modules"]
