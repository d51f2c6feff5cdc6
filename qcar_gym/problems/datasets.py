"""A dataset of optimal designs: the reference optimum of a problem at many conditions -- its rows, sampling and
penalty pooling. The build itself, a long job on the run infrastructure, is ``qcar dataset``
(:func:`experiments.tracks.dataset.build_dataset`): it solves the reference optimum (the project's deterministic
reference solver, constrained on a constrained problem) at each condition of a seeded uniform sample or a
full-factorial grid of the problem's condition space, one :func:`solve_row` each, and writes in ``DIR``:

* ``dataset.csv`` (always) and ``dataset.parquet`` (with pyarrow, the ``data`` extra): one row per condition --
  the conditions, ``feasible`` (whether the condition has a feasible design), the reference design
  ``k_c, c_c, k_s, c_s``, ``objective`` (its value), every metric and constraint value at it, on a constrained
  problem the condition's share of the exact-penalty rule (:mod:`qcar_gym.problems.penalty`: ``penalty_bound`` = ``r``,
  NaN where infeasible, and ``penalty_f_min, penalty_f_max, penalty_v_max`` over the rule's 7^4 grid), the
  solver's ``nfev`` and the problem ``fingerprint``; on the paper problem with ``J_mixed`` also the ideal point
  ``ideal_HA, ideal_CF, ideal_SD, ideal_TD`` it was normalised by. Infeasible conditions have empty (NaN) design,
  objective and metric cells.
* ``card.json``: problem and its keywords, objective, package version, sampling (method, n/seed or levels),
  solver (name, version, accuracy), columns with units, counts and times; on a constrained problem
  ``penalty`` (the rule pooled over every row: the contextual env's default weight, :func:`dataset_penalty`),
  ``penalty_rule`` and ``penalty_bound_max`` (the largest ``r``).

Rows are appended to ``rows.jsonl`` as they finish, so an interrupted build keeps them: the same call resumes
(a folder holding another dataset's rows is refused; a damaged line is solved again).

A small grid dataset per problem ships in the package (``qcar_gym/data/datasets/<problem>-<objective>/``), loaded
by :func:`shipped_dataset`; the contextual env takes its regret from it when the condition is on its grid.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qcar_gym.problems.conditions import ConditionSpace
from qcar_gym.problems.dataset_io import Dataset, read_dataset
from qcar_gym.problems.penalty import PenaltyTerms, penalty_over_conditions, penalty_rule, penalty_terms
from qcar_gym.problems.registry import make_problem
from qcar_gym.problems.store import NoFeasibleDesign, shipped_dataset

#: Accuracy the reference solver guarantees (and its tests check) for each row's optimum.
#: The most conditions a dataset may have: each one is a reference solve, so more is a typo, not a plan.
MAX_ROWS = 1_000_000
SOLVER_ACCURACY = "global over the box, deterministic, objective within 1e-6 relative of the true minimum"


@dataclass(frozen=True)
class Sampling:
    """How the conditions of a dataset are chosen: ``method="uniform"`` (``n`` conditions drawn from
    ``numpy.random.default_rng(seed)``, :meth:`ConditionSpace.sample`) or ``method="grid"`` (full factorial,
    ``levels`` values per continuous condition, :meth:`ConditionSpace.grid`)."""

    method: str = "uniform"
    n: int = 256
    seed: int = 0
    levels: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        if self.method not in ("uniform", "grid"):
            raise ValueError(f"sampling method must be 'uniform' or 'grid', got {self.method!r}")
        for name in ("n", "seed"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < (1 if name == "n" else 0):
                raise ValueError(f"sampling {name} must be an integer >= {1 if name == 'n' else 0}, got {v!r}")
        if self.n > MAX_ROWS:
            raise ValueError(f"sampling n={self.n!r}: at most {MAX_ROWS:_} conditions (each is a reference solve)")
        if isinstance(self.levels, dict):
            object.__setattr__(self, "levels", tuple(sorted(self.levels.items())))
        for name, k in self.levels:
            if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 1:
                raise ValueError(f"sampling levels[{name!r}] must be a positive integer (values of that condition), "
                                 f"got {k!r}")
        if self.levels and math.prod(k for _, k in self.levels) > MAX_ROWS:
            raise ValueError(f"sampling levels {dict(self.levels)}: a grid of {math.prod(k for _, k in self.levels):_} "
                             f"conditions; at most {MAX_ROWS:_} (each is a reference solve)")

    def conditions(self, space: ConditionSpace) -> dict[str, np.ndarray]:
        """The conditions this sampling picks from ``space``."""
        if self.method == "uniform":
            return space.sample(np.random.default_rng(self.seed), self.n)
        return space.grid(dict(self.levels) if self.levels else 5)

    def to_dict(self) -> dict:
        if self.method == "uniform":
            return {"method": "uniform", "n": self.n, "seed": self.seed, "generator": "numpy.random.default_rng"}
        return {"method": "grid", "levels": dict(self.levels) or 5}


def default_objective(problem: str) -> str:
    """The problem's default objective (``make_problem(problem).default_objective``)."""
    return make_problem(problem).default_objective


def solve_row(problem: str, objective: str, condition: dict[str, Any], problem_kwargs: dict | None = None) -> dict:
    """One dataset row: the reference optimum of ``problem`` at ``condition`` with its metrics and constraints."""
    prob = make_problem(problem, **(problem_kwargs or {})).with_conditions(**condition)
    key = prob.canonical(objective)
    row: dict[str, Any] = dict(condition)
    nan = float("nan")
    try:
        ref = prob.reference(key)
    except NoFeasibleDesign:
        ref = None
    row["feasible"] = ref is not None
    metric = prob.metric_of(key)
    for j, name in enumerate(prob.design_names):
        row[name] = nan if ref is None else float(ref.x[j])
    row["objective"] = nan if ref is None else float(ref.fun)
    values = {} if ref is None else {k: float(v[0]) for k, v in prob.evaluate(ref.x).items()}
    for k in prob.metric_names:
        row[k] = values.get(k, nan)
    cons = {} if ref is None else {k: float(v[0]) for k, v in prob.constraints(ref.x).items()}
    for k in prob.constraint_names:
        row[k] = cons.get(k, nan)
    row.update(prob.dataset_columns(key))
    if prob.constraint_names:  # this condition's share of the exact-penalty rule (qcar_gym.problems.penalty)
        terms = penalty_terms(prob, key, None if ref is None else ref.fun)
        row["penalty_bound"] = nan if ref is None else terms.r
        row["penalty_f_min"], row["penalty_f_max"], row["penalty_v_max"] = terms.f_min, terms.f_max, terms.v_max
    row["nfev"] = 0 if ref is None else int(ref.nfev)
    row["fingerprint"] = prob.fingerprint()
    if ref is not None and metric in values and not math.isclose(values[metric], ref.fun, rel_tol=1e-9):
        raise RuntimeError(f"reference value {ref.fun!r} differs from the evaluation {values[metric]!r}")
    return row


def row_terms(row) -> PenaltyTerms:
    """A row's share of the exact-penalty rule (``r`` is 0 at an infeasible condition)."""
    r = float(row["penalty_bound"])
    return PenaltyTerms(r=0.0 if math.isnan(r) else r, f_min=float(row["penalty_f_min"]),
                        f_max=float(row["penalty_f_max"]), v_max=float(row["penalty_v_max"]))


_PENALTY_MEMO: dict[tuple, float] = {}


def dataset_penalty(data: Dataset) -> float:
    """The exact-penalty rule (:mod:`qcar_gym.problems.penalty`) pooled over EVERY condition of a constrained problem's
    dataset, for the dataset's objective: the default weight of a contextual env drawing from those conditions.

    A card written under the current rule holds it (``card["penalty"]``, ``card["penalty_rule"]``). An older card
    (before the rule was shared: it lacks them, or names another rule) is not wrong, only incomplete: the rule is
    computed now from its rows (their ``objective`` column as ``f*``, the grid evaluated at each condition) and
    memoised in this process."""
    card = data.card
    if card.get("penalty_rule") == penalty_rule() and "penalty" in card:
        return float(card["penalty"])
    names = [c["name"] for c in card["conditions"]]
    key = (card["problem"], card["objective"], json.dumps(card.get("problem_kwargs", {}), sort_keys=True),
           tuple(data.columns["fingerprint"]))
    if key not in _PENALTY_MEMO:
        base = make_problem(card["problem"], **card.get("problem_kwargs", {}))
        conditions = [{k: data.columns[k][i].item() for k in names} for i in range(len(data))]
        optima = [float(data.columns["objective"][i]) if data.columns["feasible"][i] else None
                  for i in range(len(data))]
        _PENALTY_MEMO[key] = penalty_over_conditions(base, card["objective"], conditions, optima)
    return _PENALTY_MEMO[key]


__all__ = ["Dataset", "SOLVER_ACCURACY", "Sampling", "dataset_penalty", "default_objective", "read_dataset",
           "row_terms", "shipped_dataset", "solve_row"]
