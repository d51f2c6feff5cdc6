"""What one design episode is, shared by the design env, its vector env, the MO env and the SB3 adapter.

A :class:`DesignTask` holds the configuration of a design env -- a registered problem (through the Problem contract
only), its objective, the penalty of the constraint violation and the metrics reported -- and knows how to

* start an episode (:meth:`DesignTask.start_episode`): the problem of the episode (a fresh random instance when the
  problem draws one, e.g. a random ISO 8608 road, with what to report of it);
* evaluate a batch of actions in ONE call of the problem (:meth:`DesignTask.outcome`), returning rewards
  ``-(f + penalty * violation)`` and the info as columns (arrays over the batch); :func:`info_row` cuts one
  episode's info out of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qcar_gym.envs.spaces import action_to_design
from qcar_gym.problems.registry import make_problem


@dataclass
class Outcome:
    """Result of evaluating a batch of ``n`` actions on one problem.

    Attributes
    ----------
    rewards : ndarray (n,) float64
        ``-(f + penalty * violation)`` of each mapped design.
    info : dict
        Columns: ``"x"`` ``(n, d)``, each reported metric ``(n,)``, on a constrained problem each constraint value,
        ``"violation"`` and ``"feasible"``, and what the episode's problem instance reports (e.g. ``"road_seed"``).
    """

    rewards: np.ndarray
    info: dict = field(default_factory=dict)


def check_penalty(penalty, constrained: bool) -> float | None:
    """A given penalty as a float (``None`` stays ``None``); ``ValueError`` for a penalty on an unconstrained
    problem, or one that is not a finite number >= 0."""
    if penalty is None:
        return None
    if not constrained:
        raise ValueError(f"penalty applies to problems with constraints only (this one has none), got "
                         f"penalty={penalty!r}")
    bad = isinstance(penalty, (bool, np.bool_, str, bytes))
    try:
        p = float(penalty)
    except (TypeError, ValueError):
        bad = True
    if bad or not math.isfinite(p) or p < 0:
        raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
    return p


def default_info_metrics(problem, metric: str, info_metrics=None) -> tuple[str, ...]:
    """The metrics a step reports: ``info_metrics`` checked against the problem, or by default every
    metric except the problem's ``costly_metrics`` (those that need a reference solve per condition) unless one
    is the objective's metric."""
    if info_metrics is not None:
        return problem.known_metrics(info_metrics)
    return tuple(k for k in problem.metric_names if k not in problem.costly_metrics or k == metric)


class DesignTask:
    """Configuration and evaluation of the one-step design episode on a registered problem.

    Parameters
    ----------
    objective : str, optional
        One of the problem's objectives (aliases accepted, e.g. ``"J_mixed"``); default the problem's default.
        The reward is ``-(f + penalty * v)`` with ``f`` this objective and ``v = sum_j max(g_j, 0)`` the total
        constraint violation (``0`` for a box-bounded problem).
    problem : str
        A registered problem name (:func:`qcar_gym.problem_names`): ``"paper"`` (default), ``"ride"``,
        ``"robust"`` or one registered by a user.
    penalty : float, optional
        Constrained problems only: weight of the violation; default the problem's ``default_penalty(objective)``
        (the project's one exact-penalty rule). Must be finite and >= 0.
    info_metrics : sequence of str, optional
        Metrics reported in the step info. Default: every metric except the problem's ``costly_metrics`` (the
        paper problem's ``J_mixed``, whose ideal point off the preset costs a reference solve) unless one is the
        objective's.
    **problem_kwargs
        The problem's keywords (``make_problem(problem, **problem_kwargs)``): e.g. ``road=``, ``road_kwargs=``,
        Params overrides for the paper problem; ``road_class=``, ``speed=``, ``s_max=`` for the ride problem.

    Raises
    ------
    ValueError
        Unknown problem, objective, metric or keyword, or a bad penalty (checked at construction).
    """

    def __init__(self, objective: str | None = None, *, problem: str = "paper", penalty: float | None = None,
                 info_metrics=None, **problem_kwargs):
        self.problem_name = problem
        self.problem_kwargs = dict(problem_kwargs)
        self.base = make_problem(problem, **problem_kwargs)
        self.objective = self.base.canonical(objective)
        self.metric = self.base.metric_of(self.objective)
        self.constrained = bool(self.base.constraint_names)
        given = check_penalty(penalty, self.constrained)
        self.penalty = given if given is not None else (
            self.base.default_penalty(self.objective) if self.constrained else 0.0)
        self.info_metrics = default_info_metrics(self.base, self.metric, info_metrics)
        #: Whether each episode draws a new random problem instance (a random road, say).
        self.draws_instances = bool(self.base.draws_instances)
        self.observation = self.base.observation()
        self.observation_high = self.base.observation_high()
        self.bounds = self.base.bounds

    def start_episode(self, rng: np.random.Generator, options: dict | None = None):
        """A single env's episode start (its ``reset``): ``(problem, observation, reset info)``; the problem
        instance is drawn from ``rng`` (the env's ``np_random``) when the problem draws one, else ``rng`` is left
        untouched. Non-empty ``options`` raise ``ValueError`` (no reset option is supported)."""
        if options:
            raise ValueError(f"reset options are not supported by this env, got keys {sorted(options)}")
        problem, info = self.base.draw_instance(rng) if self.draws_instances else (self.base, {})
        return problem, self.observation.copy(), dict(info)

    def objective_function(self, problem=None):
        """Batched ``f(X) -> (n,)`` of what the reward is minus, on ``problem`` (default the task's own):
        the objective plus ``penalty`` times the total violation (one pass for both)."""
        return PenalisedObjective(self.base if problem is None else problem, self.metric, self.penalty)

    def outcome(self, problem, actions: np.ndarray, instance_info: dict | None = None, *,
                batched: bool = True) -> Outcome:
        """Map actions onto designs and evaluate them in one call of ``problem``.

        ``actions`` is a batch ``(n, d)``, or one action ``(d,)`` when ``batched=False`` (then ``n = 1``).
        Raises ``ValueError`` for actions that are non-finite, of the wrong shape or outside ``[-1, 1]``.
        """
        X = action_to_design(actions, problem.bounds, batched=batched).reshape(-1, len(problem.bounds))
        names = (*dict.fromkeys((*self.info_metrics, self.metric)), *problem.constraint_names)
        m = problem.values(X, None, names)
        info = {"x": X, **{k: np.asarray(m[k], dtype=np.float64) for k in self.info_metrics}}
        f = np.asarray(m[self.metric], dtype=np.float64)
        if self.constrained:
            violation = problem.violation(X)  # the same batch: served by the one pass above
            info.update({k: np.asarray(m[k], dtype=np.float64) for k in problem.constraint_names})
            info["violation"] = violation
            info["feasible"] = violation == 0.0
            f = f + self.penalty * violation
        info.update(instance_info or {})
        return Outcome(rewards=-f, info=info)


class PenalisedObjective:
    """Batched, picklable ``f(X) = objective(X) + penalty * violation(X)`` of a problem (one pass for both)."""

    def __init__(self, problem, metric: str, penalty: float):
        self.problem, self.metric, self.penalty = problem, metric, float(penalty)

    def __call__(self, X) -> np.ndarray:
        f = self.problem.values(X, None, (self.metric, *self.problem.constraint_names))[self.metric]
        if not self.problem.constraint_names:
            return f.copy()
        return f + self.penalty * self.problem.violation(X)


def info_row(columns: dict, i: int) -> dict:
    """Episode ``i``'s info from batch columns: ``"x"`` a ``(d,)`` array, metrics Python floats, flags bools."""
    row = {}
    for key, value in columns.items():
        if key == "x":
            row[key] = np.array(value[i], dtype=np.float64)
        elif isinstance(value, dict):
            row[key] = dict(value)
        elif isinstance(value, (int, str)):
            row[key] = value
        elif isinstance(value, np.ndarray) and value.dtype == np.bool_:
            row[key] = bool(value[i])
        else:
            row[key] = float(value[i])
    return row


__all__ = ["DesignTask", "Outcome", "PenalisedObjective", "check_penalty", "default_info_metrics", "info_row"]
