"""The problem registry: every named design problem, as a lazy ``"module:factory"`` string (as Gymnasium registers
its envs), so registering imports nothing.

>>> import qcar_gym
>>> qcar_gym.problem_names()
('paper', 'ride', 'robust', 'codesign')
>>> prob = qcar_gym.make_problem("ride", road_class="D", speed=15.0)

A third-party package registers its problems either by calling :func:`register_problem` or through the entry-point
group :data:`ENTRY_POINT_GROUP` (``qcar_gym.problems``) in its ``pyproject.toml``::

    [project.entry-points."qcar_gym.problems"]
    my-problem = "my_package.problem:make_my_problem"

Each factory takes the problem's keywords and returns a :class:`~qcar_gym.problems.base.Problem`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
from dataclasses import dataclass
from typing import Any, Callable

#: Entry-point group of third-party problems.
ENTRY_POINT_GROUP = "qcar_gym.problems"
_ENTRY = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")


@dataclass(frozen=True)
class ProblemSpec:
    """A registered problem: its ``name``, ``entry_point`` (a ``"module:factory"`` string or a callable) and a
    one-line ``description``."""

    name: str
    entry_point: str | Callable
    description: str = ""

    def load(self) -> Callable:
        """The factory (importing its module on first use)."""
        if callable(self.entry_point):
            return self.entry_point
        module, attr = self.entry_point.split(":")
        try:
            obj = importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"problem {self.name!r}: cannot import {module!r} of its entry point "
                             f"{self.entry_point!r} ({exc})") from None
        for part in attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise ValueError(f"problem {self.name!r}: module {module!r} has no {attr!r} (entry point "
                                 f"{self.entry_point!r})") from None
        return obj


_REGISTRY: dict[str, ProblemSpec] = {}
_ENTRY_POINTS_LOADED = False


def register_problem(name: str, entry_point: str | Callable, *, description: str = "") -> None:
    """Register a problem: ``entry_point`` a ``"module:factory"`` string (imported on first use) or a callable
    ``factory(**kwargs) -> Problem``. Re-registering the same entry point is a no-op; another one under a taken
    name raises ``ValueError``, as do a name that is not a non-empty string and a malformed entry point."""
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", name):
        raise ValueError(f"problem name must be a non-empty string of letters, digits and _.+-, got {name!r}")
    if not (callable(entry_point) or (isinstance(entry_point, str) and _ENTRY.fullmatch(entry_point))):
        raise ValueError(f"entry point of problem {name!r} must be 'module:factory' or a callable, got "
                         f"{entry_point!r}")
    old = _REGISTRY.get(name)
    if old is not None and old.entry_point != entry_point:
        raise ValueError(f"problem {name!r} is already registered (entry point {old.entry_point!r})")
    _REGISTRY[name] = ProblemSpec(name, entry_point, description)


def unregister_problem(name: str) -> None:
    """Forget a registered problem (a plugin reloaded, a test's own problem); ``ValueError`` for an unknown name."""
    if name not in _REGISTRY:
        raise ValueError(f"problem {name!r} is not registered; registered: {list(_REGISTRY)}")
    del _REGISTRY[name]
    _SPACES.pop(name, None)


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            register_problem(ep.name, ep.value, description=f"from entry point of {ep.dist.name if ep.dist else '?'}")


def problem_names() -> tuple[str, ...]:
    """Names of the registered problems (built-in first, then others in registration order)."""
    _load_entry_points()
    return tuple(_REGISTRY)


def problem_spec(name: str) -> ProblemSpec:
    """The :class:`ProblemSpec` of a registered problem; ``ValueError`` naming the registered ones otherwise."""
    if not isinstance(name, str) or name not in _REGISTRY:
        _load_entry_points()
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"unknown problem {name!r}; registered: {list(_REGISTRY)}")
    return _REGISTRY[name]


def make_problem(name: str = "paper", **kwargs):
    """The registered problem ``name`` built with its keywords (see each factory); ``ValueError`` for an unknown
    name or a bad keyword, naming the allowed ones."""
    factory = problem_spec(name).load()
    try:
        return factory(**kwargs)
    except TypeError as exc:
        if exc.__traceback__ is not None and exc.__traceback__.tb_next is None:  # the call itself: bad keywords
            raise ValueError(f"problem {name!r}: {exc}") from None
        raise


_SPACES: dict[str, Any] = {}


def condition_space(name: str):
    """The :class:`~qcar_gym.problems.conditions.ConditionSpace` of the registered problem ``name`` with its default
    keywords; ``ValueError`` for a problem without conditions."""
    if name not in _SPACES:
        space = make_problem(name).condition_space
        if space is None:
            raise ValueError(f"problem {name!r} has no conditions; problems with conditions: "
                             f"{[n for n in problem_names() if _has_conditions(n)]}")
        _SPACES[name] = space
    return _SPACES[name]


def _has_conditions(name: str) -> bool:
    try:
        return make_problem(name).condition_space is not None
    except ValueError:
        return False


def reference_for(name: str, conditions: dict[str, Any], objective: str | None = None, **problem_kwargs):
    """The reference optimum (``.x, .fun, .nfev``) of problem ``name`` at ONE condition ``{condition: scalar}`` (a
    subset of its condition names; the rest keep the problem's defaults), ``objective`` default the problem's
    default, ``problem_kwargs`` its other keywords. Raises
    :class:`~qcar_gym.problems.store.NoFeasibleDesign` where no design is feasible at that condition."""
    space = condition_space(name)
    c = space.check(conditions, 1)
    both = sorted(set(c) & set(problem_kwargs))
    if both:
        raise ValueError(f"{both} given both as conditions and as problem keywords")
    return make_problem(name, **problem_kwargs).with_conditions(**space.row(c, 0)).reference(objective)


register_problem("paper", "qcar_gym.problems.paper.problem:make_paper_problem",
                 description="Gündoğdu's step-road design problem (paper eqs. 1-5)")
register_problem("ride", "qcar_gym.problems.ride.problem:make_ride_problem",
                 description="constrained random-road ride comfort (ISO 8608 road, ISO 2631-1 Wk)")
register_problem("robust", "qcar_gym.problems.robust.problem:make_robust_problem",
                 description="a base problem's metrics over a driver-mass distribution (mean or worst case)")
register_problem("codesign", "qcar_gym.problems.codesign.problem:make_codesign_problem",
                 description="passive design for the LQR-controlled closed loop (active control co-design)")

__all__ = ["ENTRY_POINT_GROUP", "ProblemSpec", "condition_space", "make_problem", "problem_names", "problem_spec",
           "reference_for", "register_problem", "unregister_problem"]
