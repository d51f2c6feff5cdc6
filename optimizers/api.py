"""``optimizers.minimize``: the one entry point every caller uses."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .box import as_bounds
from .checks import is_int
from .budget import BudgetedObjective, BudgetExhausted, Callback
from .registry import constrained_methods, constraint_handling, get_optimizer, make_options
from .result import OptimizeResult
from .seeding import as_generator


def minimize(name: str, f: Callable[[np.ndarray], np.ndarray], bounds, *, budget: int, seed,
             constraints: Callable[[np.ndarray], np.ndarray] | None = None, callback: Callback | None = None,
             **options) -> OptimizeResult:
    """Minimise a batched objective over a box with a registered method.

    Parameters
    ----------
    name : str
        A name from :func:`optimizers.available` (``"cmaes"``, ``"de"``, ``"ga"``, ``"random"``, ``"rl"``).
    f : callable
        ``f(X) -> (n,)`` for ``X`` of shape ``(n, d)``, finite values.
    bounds : array_like (d, 2)
        The box ``[low, high]`` per coordinate. No evaluation ever falls outside it.
    budget : int
        Maximum number of evaluations (``>= 1``); never exceeded.
    seed : int or numpy.random.Generator
        The only source of randomness; converted once. Same seed, same history.
    constraints : callable, optional
        ``g(X) -> (n, k)``, ``g <= 0`` feasible, finite values. One evaluation is ``f`` and ``g`` on the same
        design (both called once per batch by the shared wrapper). ``cmaes`` uses pycma's augmented
        Lagrangian (``cma.ConstrainedFitnessAL``), ``de`` scipy's ``NonlinearConstraint``, ``ga``/``random``/
        ``rl`` Deb's feasibility rule (:mod:`optimizers.feasibility`), ``multistart`` SLSQP local runs
        (:func:`optimizers.constraint_handling` lists them); a method that cannot use constraints (the peer
        adapters, user functions) raises ``ValueError``.
    callback : callable, optional
        ``callback(progress)`` with an :class:`~optimizers.budget.Progress` after every evaluated batch;
        returning ``True`` stops the run.
    **options
        The method's options (see each method's docstring); unknown ones raise ``ValueError``.

    Returns
    -------
    OptimizeResult
        ``x``, ``fun``, ``nfev``, ``history`` (``X``, ``f``, ``best``, ``violation``, ``g``), ``message``,
        ``name``, ``seed``, ``feasible``, ``violation``. With constraints ``x`` is the best feasible design, or
        the least violating one with ``feasible=False`` when no evaluation was feasible.
    """
    cls = get_optimizer(name)
    opts = make_options(cls, options)
    box = as_bounds(bounds)
    if not callable(f):
        raise ValueError(f"f={f!r} is not callable; allowed: a function (n, d) -> (n,)")
    if constraints is not None and not callable(constraints):
        raise ValueError(f"constraints={constraints!r} is not callable; allowed: None or a function "
                         f"(n, d) -> (n, k), <= 0 feasible")
    if constraints is not None and not cls.uses_constraints(opts):
        raise ValueError(f"optimizer {name!r} cannot use constraints with options {options} (it would search as "
                         f"if there were none); methods that use them: "
                         f"{ {m: constraint_handling()[m] for m in constrained_methods()} }")
    if not is_int(budget) or budget < 1:
        raise ValueError(f"budget={budget!r}; allowed: an int >= 1")
    rng = as_generator(seed)
    objective = BudgetedObjective(f, box, int(budget), callback, constraints)
    optimizer = cls(box, int(budget), rng, opts)
    try:
        returned = optimizer.run(objective)
        message = objective.stop_reason or returned or "method stopped before the budget"
    except BudgetExhausted as stop:
        message = stop.reason
    if objective.nfev == 0:
        raise RuntimeError(f"optimizer {name!r} stopped without evaluating anything")
    return OptimizeResult(x=objective.best_x.copy(), fun=objective.best_f, nfev=objective.nfev,
                          history=objective.history(), message=message, name=name, seed=seed,
                          feasible=bool(objective.best_violation <= 0.0), violation=float(objective.best_violation))
