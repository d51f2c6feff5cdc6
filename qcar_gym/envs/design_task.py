"""What one design episode is, shared by the single env and the vector env (no logic is duplicated).

A :class:`DesignTask` holds an environment's configuration (objective, preset overrides, road) and knows how to

* build the :class:`~qcar_gym.problem.Problem` of an episode (:meth:`DesignTask.problem_for`), drawing a fresh
  ISO 8608 road seed from the env's generator when the road is random (:meth:`DesignTask.draw_road_seed`);
* evaluate a batch of actions in ONE call of the problem (:meth:`DesignTask.outcome`), returning rewards and the
  info as columns (arrays over the batch); :func:`info_row` cuts one episode's info out of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..metrics import METRICS, MIXED_TERMS, mixed_objective
from ..problem import Problem, make_problem, objective_key
from .context import context_observation
from .spaces import action_to_design

#: Metrics reported in every step info (in this order), besides ``J_mixed``.
INFO_METRICS: tuple[str, ...] = METRICS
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
    objective : str
        One of :data:`qcar_gym.OBJECTIVES` (``"J_mixed"`` is accepted for ``"mixed"``); reward = -objective.
    road : str or Road
        ``"step"``, ``"bump"``, ``"iso8608"`` or a road object (passed to :func:`qcar_gym.make_problem`).
    road_kwargs : dict, optional
        Arguments of the named road. For ``"iso8608"`` without a ``"seed"`` entry the road is random: each
        episode draws its seed from the env's ``np_random`` at reset. With ``"seed"`` given, the road is fixed.
    mixed_info : bool
        Report ``J_mixed`` and the ideal point in the step info even when the objective is an individual one.
        That needs the ideal point of the episode's problem: free for the paper preset on the step road (package
        cache), otherwise computed once by the reference solver and memoised (about 10 s on the step road
        with overrides, 1 to 1.5 min on the bump or an ISO road). Set ``False`` to keep individual objectives cheap.
        Ignored (always on) for ``objective="mixed"``.
    preset : str
        Parameter preset of :func:`qcar_gym.make_problem` (``"paper"``).
    **overrides
        Any preset override accepted by :func:`qcar_gym.make_problem` (``m, m_s, m_u, k_y, c_t, k_t, h, T, dt,
        bounds, ...``).

    Raises
    ------
    ValueError
        Unknown objective, preset, road, road argument or parameter override (checked at construction).
    """

    def __init__(self, objective: str = "mixed", *, road="step", road_kwargs: dict | None = None,
                 mixed_info: bool = True, preset: str = "paper", **overrides):
        self.objective = objective_key(objective)
        self.metric = "J_mixed" if self.objective == "mixed" else self.objective
        if not isinstance(mixed_info, (bool, np.bool_)):
            raise ValueError(f"mixed_info must be True or False, got {mixed_info!r}")
        if road_kwargs is not None and not isinstance(road_kwargs, dict):
            raise ValueError(f"road_kwargs must be a dict or None, got {road_kwargs!r}")
        self.mixed_info = bool(mixed_info) or self.objective == "mixed"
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

    def outcome(self, problem: Problem, actions: np.ndarray, road_seed: int | None = None, *,
                batched: bool = True) -> Outcome:
        """Map actions onto designs and evaluate them in one call of ``problem``.

        ``actions`` is a batch ``(n, 4)``, or one action ``(4,)`` when ``batched=False`` (then ``n = 1``).
        Raises ``ValueError`` for actions that are non-finite, of the wrong shape or outside ``[-1, 1]``.
        """
        X = action_to_design(actions, problem.bounds, batched=batched).reshape(-1, len(problem.bounds))
        m = problem.metrics(X)
        info = {"x": X, **{k: np.asarray(m[k], dtype=np.float64) for k in INFO_METRICS}}
        if self.mixed_info:
            # What Problem.evaluate computes, with the fixed problem's ideal point looked up only once.
            ideal = self.ideal_of(problem)
            m["J_mixed"] = info["J_mixed"] = np.asarray(mixed_objective(m, ideal), dtype=np.float64)
            info["ideal"] = dict(ideal)
        info.update(self.reset_info(road_seed))
        return Outcome(rewards=-np.asarray(m[self.metric], dtype=np.float64), info=info)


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
        else:
            row[key] = float(value[i])
    return row


__all__ = ["INFO_METRICS", "ROAD_SEED_HIGH", "DesignTask", "Outcome", "info_row"]
