"""The problem registry: every named design problem, and :func:`make_problem` dispatching through it.

>>> import qcar_gym
>>> qcar_gym.problem_names()
('paper', 'ride', 'robust')
>>> prob = qcar_gym.make_problem("ride", road_class="D", speed=15.0)

Built in: ``"paper"`` (the paper's step-road problem, :func:`qcar_gym.problems.paper.problem.make_paper_problem`: keywords
``road=, road_kwargs=, **Params overrides``) and ``"ride"`` (the constrained random-road problem,
:func:`qcar_gym.problems.ride.problem.make_ride_problem`: ``road_class=, speed=, s_max=, **Params overrides``) and ``"robust"``
(a base problem's metrics over a driver-mass distribution, :func:`qcar_gym.problems.robust.problem.make_robust_problem`:
``base=, objective=, statistic=, distribution=, **base keywords``).
"""

from __future__ import annotations

from typing import Callable

from qcar_gym.problems.paper.problem import make_paper_problem
from qcar_gym.problems.ride.problem import make_ride_problem
from qcar_gym.problems.robust.problem import make_robust_problem

_REGISTRY: dict[str, Callable] = {}


def register_problem(name: str, factory: Callable) -> None:
    """Register ``factory(**kwargs) -> problem`` under ``name`` (a new name; re-registering the same factory is
    a no-op, another factory under a taken name raises ``ValueError``)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"problem name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise ValueError(f"factory for problem {name!r} must be callable, got {factory!r}")
    if name in _REGISTRY and _REGISTRY[name] is not factory:
        raise ValueError(f"problem {name!r} is already registered (by {_REGISTRY[name]!r})")
    _REGISTRY[name] = factory


def problem_names() -> tuple[str, ...]:
    """Names of the registered problems, in registration order."""
    return tuple(_REGISTRY)


def make_problem(name: str = "paper", **kwargs):
    """The registered problem ``name`` built with keyword arguments (see each factory)."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"unknown problem {name!r}; available: {list(_REGISTRY)}")
    return _REGISTRY[name](**kwargs)


register_problem("paper", make_paper_problem)
register_problem("ride", make_ride_problem)
register_problem("robust", make_robust_problem)

__all__ = ["make_problem", "problem_names", "register_problem"]
