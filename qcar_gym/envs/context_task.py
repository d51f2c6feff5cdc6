"""What one contextual design episode is, shared by the contextual env, its vector env and the SB3 adapter.

A :class:`ContextTask` holds the configuration of ``qcar_gym/SeatSuspensionContext-v0`` (problem, objective,
condition distribution, constraint penalty, regret) and knows how to

* draw an episode's condition from a generator (:meth:`ContextTask.draw`) or check a given one
  (:meth:`ContextTask.condition`), and observe it (:meth:`ContextTask.observe`, the normalised condition);
* evaluate a batch of actions, each at its own condition, in ONE call of the problem's per-row evaluator
  (:meth:`ContextTask.outcome`), returning rewards and the info as columns;
* give the optimum ``f*(condition)`` behind the regret (:meth:`ContextTask.optimum`): the shipped dataset when
  the condition is one of its rows (same problem fingerprint, so same parameters and solver version), else the
  reference solver (memoised).

The action map is the package's one (:func:`qcar_gym.envs.spaces.action_to_design`) and the reward is that of
``SeatSuspension-v0`` at the episode's condition: ``-(f + penalty * total violation)`` (``-f`` on a box-bounded
problem; the paper problem's ``J_mixed`` uses the ideal point OF THAT CONDITION). Every problem with a condition
space enters through the Problem contract.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from qcar_gym.envs.spaces import action_to_design
from qcar_gym.envs.task import Outcome, check_penalty, default_info_metrics, info_row
from qcar_gym.problems.conditions import ConditionSpace
from qcar_gym.problems.datasets import dataset_penalty
from qcar_gym.problems.registry import make_problem
from qcar_gym.problems.store import shipped_dataset

class ContextTask:
    """Configuration and batched evaluation of the contextual design episode.

    Parameters
    ----------
    problem : str
        A registered problem with a condition space: ``"ride"`` (default), ``"paper"``, or one of yours.
    objective : str, optional
        The objective (default: the problem's default, ``"AW_seat"`` / ``"mixed"``).
    condition_distribution : ConditionSpace or callable, optional
        Where episodes draw their condition from ``np_random``: ``None`` -- uniform over the problem's ranges;
        a :class:`~qcar_gym.problems.conditions.ConditionSpace` of the same problem inside those ranges (e.g.
        ``qcar_gym.condition_space("ride").restrict(road_class=("A", "B", "C"))``) -- uniform over it; or a
        callable ``rng -> {name: scalar}`` (checked against the ranges every draw).
    regret_info : bool
        Put ``regret = f - f*(condition)`` in the step info (``f`` what the reward is minus; ``nan`` where the
        condition has no feasible design) and ``"optimum"`` (``f*``).
    penalty : float, optional
        Constrained problems only: weight of the total violation in the reward. Default :meth:`default_penalty`.
    info_metrics : sequence of str, optional
        Metrics reported in the step info (default: every metric except the problem's ``costly_metrics`` --
        the paper's ``J_mixed``, which needs each condition's ideal point -- unless one is the objective).
    **problem_kwargs
        The problem's other keywords (e.g. ``s_max=0.05``); the conditions themselves come per episode.
    """

    def __init__(self, problem: str = "ride", objective: str | None = None, *, condition_distribution=None,
                 regret_info: bool = False, penalty: float | None = None, info_metrics=None, **problem_kwargs):
        if not isinstance(problem, str):
            raise ValueError(f"problem must be a problem name string, got {problem!r}")
        self.problem_name = problem
        self.problem_kwargs = dict(problem_kwargs)
        self.base = make_problem(problem, **self.problem_kwargs)
        if self.base.condition_space is None:
            raise ValueError(f"problem {problem!r} has no conditions: the contextual env needs a problem with a "
                             "condition space")
        self.space: ConditionSpace = self.base.condition_space
        given = sorted(set(problem_kwargs) & set(self.space.names))
        if given:
            raise ValueError(f"{given} are the env's conditions (drawn per episode or passed in reset options), "
                             f"not keywords; restrict them with condition_distribution=")
        self.objective = self.base.canonical(objective)
        self.metric = self.base.metric_of(self.objective)
        self.info_metrics = default_info_metrics(self.base, self.metric, info_metrics)
        if not isinstance(regret_info, (bool, np.bool_)):
            raise ValueError(f"regret_info must be True or False, got {regret_info!r}")
        self.regret_info = bool(regret_info)
        self._draw = self._distribution(condition_distribution)
        self.constrained = bool(self.base.constraint_names)
        p = check_penalty(penalty, self.constrained)
        self.penalty = p if p is not None else (self.default_penalty() if self.constrained else 0.0)
        self.observation_space = self.space.gym_space
        self.bounds = self.base.bounds
        self._optima: dict[tuple, float] = {}

    # Conditions -------------------------------------------------------------------------------------
    def _distribution(self, dist) -> Callable[[np.random.Generator], dict]:
        if dist is None:
            return lambda rng: self.space.row(self.space.sample(rng, 1), 0)
        if isinstance(dist, ConditionSpace):
            if dist.problem != self.problem_name or dist.names != self.space.names:
                raise ValueError(f"condition_distribution must be a space of problem {self.problem_name!r} with "
                                 f"conditions {self.space.names}, got {dist!r}")
            for name, b in dist.ranges.items():  # inside the problem's ranges
                self.space.restrict(**{name: b})
            return lambda rng: dist.row(dist.sample(rng, 1), 0)
        if callable(dist):
            return lambda rng: self.condition(dist(rng))
        raise ValueError(f"condition_distribution must be None, a ConditionSpace or a callable rng -> conditions, "
                         f"got {dist!r}")

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's condition ``{name: float or str}`` drawn from ``rng``."""
        return self.condition(self._draw(rng))

    def condition(self, conditions: dict[str, Any]) -> dict[str, Any]:
        """A full condition from ``conditions`` (checked against the problem's ranges; names not given take the
        base problem's values, e.g. ``road_class="C"``, ``speed=25`` for ride)."""
        c = self.space.check(conditions, 1)
        full = {**self.base.conditions, **self.space.row(c, 0)}
        return {k: full[k] for k in self.space.names}

    def observe(self, conditions: list[dict[str, Any]]) -> np.ndarray:
        """Observations ``(n, k)`` float32 of ``n`` conditions: the normalised condition."""
        return self.space.normalise(_columns(conditions, self.space.names))

    # Evaluation ---------------------------------------------------------------------------------------
    def outcome(self, actions: np.ndarray, conditions: list[dict[str, Any]], *, batched: bool = True) -> Outcome:
        """Map actions onto designs and evaluate each at its own condition in ONE per-row call.

        ``actions`` ``(n, 4)`` (or ``(4,)`` with ``batched=False``), ``conditions`` a list of ``n`` full conditions.
        Info columns: ``"x"`` ``(n, 4)``, every metric, on the ride problem every constraint value, ``"violation"``
        and ``"feasible"``, the condition (``"conditions"``: a dict of columns) and, with ``regret_info``,
        ``"optimum"`` and ``"regret"``.
        """
        X = action_to_design(actions, self.bounds, batched=batched).reshape(-1, len(self.bounds))
        cols = _columns(conditions, self.space.names)
        names = (*dict.fromkeys((*self.info_metrics, self.metric)), *self.base.constraint_names)
        m = self.base.values(X, cols, names)
        info: dict = {"x": X, **{k: np.asarray(m[k], dtype=np.float64) for k in self.info_metrics}}
        f = np.asarray(m[self.metric], dtype=np.float64)
        if self.constrained:
            violation = self.base.violation(X, conditions=cols)  # the same batch: served by the one pass above
            info.update({k: np.asarray(m[k], dtype=np.float64) for k in self.base.constraint_names})
            info["violation"] = violation
            info["feasible"] = violation == 0.0
            f = f + self.penalty * violation
        info["conditions"] = {k: (np.array(v, dtype=object) if v.dtype.kind in "UO" else v) for k, v in cols.items()}
        if self.regret_info:
            opt = np.array([self.optimum(c) for c in conditions])
            info["optimum"] = opt
            info["regret"] = f - opt
        return Outcome(rewards=-f, info=info)

    # Optima -------------------------------------------------------------------------------------------
    def optimum(self, condition: dict[str, Any]) -> float:
        """``f*(condition)``: the objective's reference optimum at that condition (the best FEASIBLE value on the
        ride problem; ``nan`` where no design is feasible). From the shipped dataset when the condition is one of
        its rows (same problem fingerprint: same parameters, condition and solver version), else solved by
        :func:`qcar_gym.reference_for` (memoised)."""
        key = tuple(condition[k] for k in self.space.names)
        if key not in self._optima:
            self._optima[key] = self._solve_optimum(condition)
        return self._optima[key]

    def _solve_optimum(self, condition: dict[str, Any]) -> float:
        return self.base.with_conditions(**condition).optimum(self.objective)

    def default_penalty(self) -> float:
        """Default penalty on a constrained problem: the project's one exact-penalty rule
        (:mod:`qcar_gym.problems.penalty`: ``P = 10 max(r, s)`` over a 7^4 grid of the box) pooled over every condition of
        the shipped dataset (:func:`qcar_gym.problems.datasets.dataset_penalty`): ``r`` the largest ``(f*(c) - f(x, c)) /
        v(x, c)`` over the infeasible grid designs at its feasible conditions, ``s`` the objective's range over
        all its grid designs and conditions divided by their largest violation. With a weight above ``r`` no
        infeasible grid design scores better than the constrained optimum at any grid condition; the factor
        covers designs and conditions between grid points. Needs the shipped dataset of this objective and
        problem keywords; otherwise pass ``penalty=``."""
        data = shipped_dataset(self.problem_name, self.objective)
        if data is None \
                or data.card.get("problem_kwargs", {}) != self.problem_kwargs:
            covers = None if data is None else (f"objective {data.card['objective']!r} with problem keywords "
                                                f"{data.card.get('problem_kwargs', {})}")
            raise ValueError(f"no default penalty for objective {self.objective!r} of problem {self.problem_name!r} "
                             f"with problem keywords {self.problem_kwargs} (the shipped dataset covers {covers}): "
                             f"pass penalty=")
        return dataset_penalty(data)


def _columns(conditions: list[dict[str, Any]], names) -> dict[str, np.ndarray]:
    """A list of conditions as ``{name: (n,) array}`` (str for categorical values)."""
    out = {}
    for k in names:
        vals = [c[k] for c in conditions]
        out[k] = np.array(vals, dtype=str) if isinstance(vals[0], str) else np.array(vals, dtype=float)
    return out


def context_info_row(columns: dict, i: int) -> dict:
    """Episode ``i``'s info from batch columns (bools stay bools, conditions plain values)."""
    row = {}
    for key, value in columns.items():
        if key == "conditions":
            row[key] = {k: (str(v[i]) if v.dtype.kind in "UO" else float(v[i])) for k, v in value.items()}
        elif isinstance(value, np.ndarray) and value.dtype == np.bool_:
            row[key] = bool(value[i])
        else:
            row.update(info_row({key: value}, i))
    return row


__all__ = ["ContextTask", "context_info_row"]
