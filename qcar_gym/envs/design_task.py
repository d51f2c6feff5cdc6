"""What one design episode is, shared by the single env and the vector env (no logic is duplicated).

A :class:`DesignTask` holds an environment's configuration (objective, preset overrides, road) and knows how to

* build the :class:`~qcar_gym.problems.paper.problem.Problem` of an episode (:meth:`DesignTask.problem_for`), drawing a fresh
  ISO 8608 road seed from the env's generator when the road is random (:meth:`DesignTask.draw_road_seed`);
* evaluate a batch of actions in ONE call of the problem (:meth:`DesignTask.outcome`), returning rewards and the
  info as columns (arrays over the batch); :func:`info_row` cuts one episode's info out of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qcar_gym.metrics.definitions import METRICS, MIXED_TERMS, mixed_objective
from qcar_gym.problems.paper.problem import Problem, make_problem, objective_key
from qcar_gym.envs.context import context_observation
from qcar_gym.envs.spaces import action_to_design

#: Metrics reported in every step info (in this order), besides ``J_mixed``.
INFO_METRICS: tuple[str, ...] = METRICS
#: The problems the design env takes (``problem=``).
PROBLEMS: tuple[str, ...] = ("paper", "ride", "robust")
#: Road seeds are drawn uniformly from ``[0, ROAD_SEED_HIGH)``.
ROAD_SEED_HIGH: int = 2**31 - 1


@dataclass
class Outcome:
    """Result of evaluating a batch of ``n`` actions on one problem.

    Attributes
    ----------
    rewards : ndarray (n,) float64
        ``-objective`` of each mapped design.
    info : dict
        Columns: ``"x"`` ``(n, 4)``, each metric ``(n,)``, ``"J_mixed"`` ``(n,)`` and ``"ideal"`` (a dict of
        floats, shared by the batch) when the mixed objective is reported; ``"road_seed"`` (int) on random roads.
    """

    rewards: np.ndarray
    info: dict = field(default_factory=dict)


class DesignTask:
    """Configuration and evaluation of the seat/suspension design episode.

    Parameters
    ----------
    objective : str, optional
        Paper problem: one of :data:`qcar_gym.OBJECTIVES` (``"J_mixed"`` is accepted for ``"mixed"``), default
        ``"mixed"``; reward = -objective. Ride problem: one of its metrics (``"AW_seat"``, the default, ...);
        robust problem: one of its objectives (a base metric, read with its ``statistic``, or an explicit
        ``"AW_seat_mean"`` / ``"AW_seat_worst"``; default the robust problem's own, ``AW_seat`` with the
        statistic); on both, reward = -(objective + penalty * total violation).
    problem : str
        ``"paper"`` (default), ``"ride"`` (the constrained random-road problem, :mod:`qcar_gym.problems.ride.problem`) or
        ``"robust"`` (a base problem's metrics over a driver-mass distribution, constraints for every driver,
        :mod:`qcar_gym.problems.robust.problem`). The arguments below marked *paper* apply to the paper problem only, those marked
        *constrained* to the ride and robust problems only; giving one to another problem raises ``ValueError``
        (on the robust problem ``road``, ``road_kwargs`` and ``preset`` are passed to its base problem, which
        takes them only when it is ``base="paper"``).
    road : str or Road
        *paper*: ``"step"``, ``"bump"``, ``"iso8608"`` or a road object (passed to :func:`qcar_gym.make_problem`).
    road_kwargs : dict, optional
        *paper*: arguments of the named road. For ``"iso8608"`` without a ``"seed"`` entry the road is random: each
        episode draws its seed from the env's ``np_random`` at reset. With ``"seed"`` given, the road is fixed.
    mixed_info : bool, optional
        *paper* (default ``True``): report ``J_mixed`` and the ideal point in the step info even when the objective is an individual one.
        That needs the ideal point of the episode's problem: free for the paper preset on the step road (package
        cache), otherwise computed once by the reference solver and memoised (about 10 s on the step road
        with overrides, 1 to 1.5 min on the bump or an ISO road). Set ``False`` to keep individual objectives cheap.
        Ignored (always on) for ``objective="mixed"``.
    preset : str
        *paper*: parameter preset of :func:`qcar_gym.make_problem` (``"paper"``).
    penalty : float, optional
        *constrained*: weight of the total constraint violation ``sum_j max(g_j, 0)`` in the reward; default the
        problem's ``default_penalty(objective)`` (:meth:`qcar_gym.problems.ride.problem.RideProblem.default_penalty`,
        :meth:`qcar_gym.problems.robust.problem.RobustProblem.default_penalty`: both the one rule of :mod:`qcar_gym.problems.penalty`).
        Must be finite and >= 0. A robust problem without constraints (``base="paper"``) has weight 0 and takes
        no ``penalty``.
    **overrides
        The problem's keywords: for the paper problem any preset override accepted by
        :func:`qcar_gym.make_problem` (``m, m_s, m_u, k_y, c_t, k_t, h, T, dt, bounds, ...``); for the ride problem
        also its scenario ``road_class``, ``speed``, ``s_max``; for the robust problem those of
        ``make_problem("robust", ...)`` (``base``, ``statistic``, ``distribution`` and the base's keywords).

    Raises
    ------
    ValueError
        Unknown objective, preset, road, road argument or parameter override (checked at construction).
    """

    def __init__(self, objective: str | None = None, *, problem: str = "paper", road=None,
                 road_kwargs: dict | None = None, mixed_info: bool | None = None, preset: str | None = None,
                 penalty: float | None = None, **overrides):
        if problem not in PROBLEMS:
            raise ValueError(f"problem must be {' or '.join(map(repr, PROBLEMS))}, got {problem!r}")
        self.problem_name = problem
        if problem == "ride":
            given = {k: v for k, v in (("road", road), ("road_kwargs", road_kwargs), ("mixed_info", mixed_info),
                                       ("preset", preset)) if v is not None}
            if given:
                raise ValueError(f"{sorted(given)} apply to the paper problem only, not to problem='ride' (its road is "
                                 f"set by road_class= and speed=)")
            self._init_constrained(objective, penalty, overrides)
            return
        if problem == "robust":
            if mixed_info is not None:
                raise ValueError(f"mixed_info applies to the paper problem only, not to problem='robust' (J_mixed "
                                 f"needs each driver mass's ideal point), got mixed_info={mixed_info!r}")
            base_kw = {k: v for k, v in (("road", road), ("road_kwargs", road_kwargs), ("preset", preset))
                       if v is not None}  # the base problem's keywords (base="paper" takes them)
            self._init_constrained(objective, penalty, {**overrides, **base_kw})
            return
        if penalty is not None:
            raise ValueError(f"penalty applies to problem='ride' only, or to problem='robust' (the paper problem has "
                             f"no constraints), got penalty={penalty!r}")
        objective = "mixed" if objective is None else objective
        road = "step" if road is None else road
        mixed_info = True if mixed_info is None else mixed_info
        preset = "paper" if preset is None else preset
        self.objective = objective_key(objective)
        self.metric = "J_mixed" if self.objective == "mixed" else self.objective
        if not isinstance(mixed_info, (bool, np.bool_)):
            raise ValueError(f"mixed_info must be True or False, got {mixed_info!r}")
        if road_kwargs is not None and not isinstance(road_kwargs, dict):
            raise ValueError(f"road_kwargs must be a dict or None, got {road_kwargs!r}")
        self.mixed_info = bool(mixed_info) or self.objective == "mixed"
        self.penalty = None
        self.road = road
        self.road_kwargs = dict(road_kwargs or {})
        self.preset = preset
        self.overrides = dict(overrides)
        #: Whether each episode draws a new random road (ISO 8608 without a fixed seed).
        self.draws_road = road == "iso8608" and "seed" not in self.road_kwargs
        # Builds (and so validates) the configuration now. On a fixed road every episode uses this problem; on a
        # random road it only serves validation, the observation and the box (which do not depend on the seed).
        self._fixed = self._make(0 if self.draws_road else None)
        self._fixed_ideal: dict[str, float] | None = None
        self.observation = context_observation(self._fixed)
        self.bounds = self._fixed.bounds

    def _init_constrained(self, objective, penalty, overrides) -> None:
        """The ride or robust problem: one fixed problem, reward -(f + penalty * violation)."""
        self.overrides = dict(overrides)
        if self.problem_name == "robust":
            # the env's objective is the robust problem's own (its default, fingerprint and reference)
            self._fixed = make_problem("robust", **({} if objective is None else {"objective": objective}),
                                       **self.overrides)
            self.objective = self.metric = self._fixed._key(self._fixed.default_objective)
        else:
            self._fixed = make_problem(self.problem_name, **self.overrides)
            self.objective = self.metric = self._fixed._key("AW_seat" if objective is None else objective)
        constrained = bool(self._fixed.constraint_names)
        if penalty is None:
            penalty = self._fixed.default_penalty(self.objective) if constrained else 0.0
        elif not constrained:
            raise ValueError(f"penalty applies to problems with constraints only (this robust problem's base has "
                             f"none), got penalty={penalty!r}")
        elif isinstance(penalty, (bool, np.bool_, str, bytes)) or not np.isfinite(_as_float(penalty)) \
                or _as_float(penalty) < 0:
            raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
        self.penalty = float(penalty)
        self.mixed_info = False
        self.road, self.road_kwargs, self.preset = None, {}, None
        self.draws_road = False  # one fixed problem: no road samples to draw
        self._fixed_ideal = None
        self.observation = context_observation(self._fixed)
        self.bounds = self._fixed.bounds

    @property
    def penalised(self) -> bool:
        """Whether the reward is ``-(f + penalty * violation)`` (the ride and robust problems)."""
        return self.problem_name != "paper"

    def objective_function(self, problem):
        """Batched ``f(X) -> (n,)`` of what the reward is minus: the objective, or for the ride and robust
        problems the objective plus ``penalty`` times the total violation (one pass for both)."""
        if self.penalised:
            key, pen = self.objective, self.penalty

            def f(X):
                m = problem.evaluate(X)
                return m[key] + pen * problem.violation(X)
            return f
        return problem.objective(self.objective)

    def shown_problem(self, problem):
        """The problem whose sampled response the single env renders: ``problem`` itself, or for the robust
        problem its base problem at the population's mean driver mass."""
        if self.problem_name != "robust":
            return problem
        return problem.base.with_conditions(m=problem.distribution.expected_mass)

    def _make(self, road_seed: int | None) -> Problem:
        kw = self.road_kwargs if road_seed is None else {**self.road_kwargs, "seed": int(road_seed)}
        return make_problem(self.preset, road=self.road, road_kwargs=kw, **self.overrides)

    def draw_road_seed(self, rng: np.random.Generator) -> int | None:
        """A new road seed from ``rng`` for a random road, else ``None`` (and ``rng`` is left untouched)."""
        return int(rng.integers(0, ROAD_SEED_HIGH)) if self.draws_road else None

    def problem_for(self, road_seed: int | None) -> Problem:
        """The problem of an episode on the road of ``road_seed`` (``None``: the fixed road)."""
        if road_seed is None:
            if self.draws_road:
                raise ValueError("this task draws a random road per episode: road_seed must be an int, got None")
            return self._fixed
        if not self.draws_road:
            raise ValueError(f"this task's road is fixed: road_seed must be None, got {road_seed!r}")
        return self._make(road_seed)

    def ideal_of(self, problem: Problem) -> dict[str, float]:
        """The ideal point ``{"HA", "CF", "SD", "TD"} -> J*`` of ``problem`` (the fixed problem's is kept)."""
        if problem is self._fixed:
            if self._fixed_ideal is None:
                self._fixed_ideal = {k: float(v) for k, v in problem.ideal.items() if k in MIXED_TERMS}
            return self._fixed_ideal
        return {k: float(v) for k, v in problem.ideal.items() if k in MIXED_TERMS}

    def reset_info(self, road_seed: int | None) -> dict:
        """The info returned by ``reset``: ``{"road_seed": int}`` on random roads, else empty."""
        return {} if road_seed is None else {"road_seed": int(road_seed)}

    def start_episode(self, rng: np.random.Generator, options: dict | None = None,
                      ) -> tuple[int | None, Problem, np.ndarray, dict]:
        """A single env's episode start (its ``reset``): ``(road_seed, problem, observation, reset info)``.

        Draws the road seed from ``rng`` (the env's ``np_random``) on a random road; non-empty ``options`` raise
        ``ValueError`` (no reset option is supported).
        """
        if options:
            raise ValueError(f"reset options are not supported by this env, got keys {sorted(options)}")
        road_seed = self.draw_road_seed(rng)
        return road_seed, self.problem_for(road_seed), self.observation.copy(), self.reset_info(road_seed)

    def outcome(self, problem: Problem, actions: np.ndarray, road_seed: int | None = None, *,
                batched: bool = True) -> Outcome:
        """Map actions onto designs and evaluate them in one call of ``problem``.

        ``actions`` is a batch ``(n, 4)``, or one action ``(4,)`` when ``batched=False`` (then ``n = 1``).
        Raises ``ValueError`` for actions that are non-finite, of the wrong shape or outside ``[-1, 1]``.
        """
        X = action_to_design(actions, problem.bounds, batched=batched).reshape(-1, len(problem.bounds))
        if self.penalised:
            return self._penalised_outcome(problem, X)
        m = problem.metrics(X)
        info = {"x": X, **{k: np.asarray(m[k], dtype=np.float64) for k in INFO_METRICS}}
        if self.mixed_info:
            # What Problem.evaluate computes, with the fixed problem's ideal point looked up only once.
            ideal = self.ideal_of(problem)
            m["J_mixed"] = info["J_mixed"] = np.asarray(mixed_objective(m, ideal), dtype=np.float64)
            info["ideal"] = dict(ideal)
        info.update(self.reset_info(road_seed))
        return Outcome(rewards=-np.asarray(m[self.metric], dtype=np.float64), info=info)

    def _penalised_outcome(self, problem, X: np.ndarray) -> Outcome:
        m = problem.evaluate(X)
        g = problem.constraints(X)  # the same batch: one pass
        violation = problem.violation(X)  # sum_j max(g_j, 0), served by the same pass (zeros without constraints)
        info = {"x": X, **{k: np.asarray(v, dtype=np.float64) for k, v in m.items()},
                **{k: np.asarray(v, dtype=np.float64) for k, v in g.items()},
                "violation": violation, "feasible": violation == 0.0}
        return Outcome(rewards=-(m[self.metric] + self.penalty * violation), info=info)


def _as_float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def info_row(columns: dict, i: int) -> dict:
    """Episode ``i``'s info from batch columns: ``"x"`` an ``(4,)`` array, metrics Python floats."""
    row = {}
    for key, value in columns.items():
        if key == "x":
            row[key] = np.array(value[i], dtype=np.float64)
        elif isinstance(value, dict):
            row[key] = dict(value)
        elif isinstance(value, int):
            row[key] = value
        elif isinstance(value, np.ndarray) and value.dtype == np.bool_:
            row[key] = bool(value[i])
        else:
            row[key] = float(value[i])
    return row


__all__ = ["INFO_METRICS", "PROBLEMS", "ROAD_SEED_HIGH", "DesignTask", "Outcome", "info_row"]
