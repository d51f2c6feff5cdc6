"""The default weight of the constraint violation in a penalised objective: ONE rule for every constrained use.

The design envs reward a constrained problem with ``-(f + P v)``, ``v = sum_j max(g_j, 0)`` the total violation,
and the amortised track scores designs the same way. Every default ``P`` -- :meth:`qcar_gym.problems.ride.problem.RideProblem.
default_penalty`, :meth:`qcar_gym.problems.robust.problem.RobustProblem.default_penalty`, the contextual env's
(:meth:`qcar_gym.envs.context_task.ContextTask.default_penalty`) and the amortised track's -- is this rule::

    P = PENALTY_FACTOR * max(r, s)        (PENALTY_FACTOR = 10)

over the designs ``x`` of the ``PENALTY_GRID^d`` full-factorial grid of the box (``PENALTY_GRID = 7`` points per
axis, ends included; :func:`penalty_designs`), pooled over the conditions ``c`` the weight serves (one condition
for a problem's own default, the conditions of a dataset or of a test set otherwise):

* ``r = max (f*(c) - f(x, c)) / v(x, c)`` over the pairs with ``v > 0`` at conditions that have a feasible design
  (``f*(c)`` the best feasible value; ``0`` when no pair qualifies or every such ratio is negative). With
  ``P > r`` no infeasible grid design scores better than the constrained optimum of its condition: ``f + P v`` is
  an exact penalty on the grid (a linear penalty cannot make EVERY infeasible design worse than every feasible
  one: near the boundary ``v`` tends to 0). ``r`` is bounded by the constraints' Lagrange multipliers near the
  optimum; the factor 10 covers designs between grid points (tested on finer grids and dense samples).
* ``s = (max f - min f) / max v`` over all pairs (``max f - min f`` when no grid design violates anything): the
  largest violation then costs at least ten objective ranges, so the penalty also dominates where no constraint
  binds at the optimum, and it is all there is where no condition has a feasible design.

``s`` is pooled over the conditions (one range over one max violation), not a max of per-condition ratios: a
condition where every design is nearly feasible (class A road, low speed: ``max v`` ~ 1e-5 on the ride problem)
has a per-condition ratio of thousands, and a max over conditions would let it weigh every other condition's
violations by that (on the shipped ride grid: three orders of magnitude above the pooled value). ``r`` pooled IS
the max of the per-condition ``r``. For one condition the rule is the same either way.

Each condition's share of the rule is its :class:`PenaltyTerms` (``r``, ``f_min``, ``f_max``, ``v_max``); the
dataset stores them per row (:mod:`qcar_gym.problems.datasets`), so a weight over any set of its conditions is a pooling of
rows. Units of ``P``: objective per unit of total violation. The grid (7^4 = 2 401 designs) is the dataset's; it
was 11^4 for the ride problem before this rule was shared: ``s`` differs by 0.2 % between the two grids
(38.97 vs 39.04 for ``AW_seat`` in the default scenario, 39.02 on 15^4), and ``r`` is covered by the factor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from qcar_gym.references.solver import unit_grid, unit_to_box

#: Safety factor of the rule (designs between grid points).
PENALTY_FACTOR: float = 10.0
#: Points per axis of the box grid the rule is taken on.
PENALTY_GRID: int = 7
#: Version of the rule (bump it whenever factor, grid or formula change; datasets record it).
PENALTY_RULE_VERSION: int = 1


def penalty_rule() -> dict:
    """What identifies the rule (stored in dataset cards; a card with another rule is not reused)."""
    return {"version": PENALTY_RULE_VERSION, "factor": PENALTY_FACTOR, "grid": PENALTY_GRID}


@dataclass(frozen=True)
class PenaltyTerms:
    """One condition's (or a pool's) share of the rule.

    Attributes
    ----------
    r : float
        ``max(0, max (f* - f(x)) / v(x))`` over the infeasible grid designs (0 without a feasible optimum).
    f_min, f_max : float
        Range of the objective over the grid.
    v_max : float
        Largest total violation over the grid (0 when every grid design is feasible).
    """

    r: float
    f_min: float
    f_max: float
    v_max: float

    @property
    def s(self) -> float:
        """The spread term ``(f_max - f_min) / v_max`` (``f_max - f_min`` when ``v_max = 0``)."""
        spread = self.f_max - self.f_min
        return spread / self.v_max if self.v_max > 0 else spread

    @property
    def weight(self) -> float:
        """``PENALTY_FACTOR * max(r, s)``."""
        return PENALTY_FACTOR * max(self.r, self.s)

    def to_dict(self) -> dict[str, float]:
        return {"r": self.r, "f_min": self.f_min, "f_max": self.f_max, "v_max": self.v_max}


def pool(terms: Iterable[PenaltyTerms]) -> PenaltyTerms:
    """The terms of a set of conditions: the max ``r``, the range of ``f`` over all, the max ``v``."""
    terms = list(terms)
    if not terms:
        raise ValueError("pool needs the penalty terms of at least one condition, got none")
    return PenaltyTerms(r=max(t.r for t in terms), f_min=min(t.f_min for t in terms),
                        f_max=max(t.f_max for t in terms), v_max=max(t.v_max for t in terms))


def grid_terms(f: np.ndarray, v: np.ndarray, best: float | None) -> PenaltyTerms:
    """The terms of one condition from its grid values ``f`` (n,) and ``v`` (n,) (``v >= 0``) and its best
    feasible value ``best`` (``None`` or NaN: the condition has no feasible design, ``r = 0``)."""
    f = np.asarray(f, dtype=float)
    v = np.asarray(v, dtype=float)
    if f.ndim != 1 or f.shape != v.shape or f.size == 0:
        raise ValueError(f"f and v must be non-empty (n,) arrays of the same shape, got {f.shape} and {v.shape}")
    if not (np.isfinite(f).all() and np.isfinite(v).all()) or (v < 0).any():
        raise ValueError("f and v must be finite and v >= 0 (a total violation)")
    bad = v > 0
    r = 0.0
    if best is not None and not math.isnan(best) and bad.any():
        r = max(0.0, float(((best - f[bad]) / v[bad]).max()))
    return PenaltyTerms(r=r, f_min=float(f.min()), f_max=float(f.max()), v_max=float(v.max()))


def penalty_designs(bounds: np.ndarray, grid: int = PENALTY_GRID) -> np.ndarray:
    """The rule's designs: the ``grid^d`` full-factorial grid of the box ``bounds`` (d, 2)."""
    bounds = np.asarray(bounds, dtype=float)
    return unit_to_box(unit_grid(bounds.shape[0], grid), bounds)


def penalty_terms(problem, objective: str, best: float | None, *, grid: int = PENALTY_GRID) -> PenaltyTerms:
    """The terms of ``problem`` (at its own condition) for ``objective``: its objective and total violation
    (``problem.objective(objective)``, ``problem.violation``) on the rule's grid, with ``best`` its best feasible
    value (``None`` if it has none)."""
    X = penalty_designs(problem.bounds, grid)
    return grid_terms(problem.objective(objective)(X), problem.violation(X), best)


def _best_feasible(problem, objective: str) -> float | None:
    """``problem.reference(objective).fun``, or ``None`` where the problem has no feasible design."""
    from qcar_gym.problems.store import NoFeasibleDesign

    try:
        return float(problem.reference(objective).fun)
    except NoFeasibleDesign:
        return None


_MEMO: dict[tuple, float] = {}


def exact_penalty(problem, objective: str, *, grid: int = PENALTY_GRID) -> float:
    """The rule's weight for ``problem`` at its own condition (its reference optimum as ``f*``); ``0.0`` for a
    problem without constraints. Memoised per problem fingerprint, objective and grid."""
    if not getattr(problem, "constraint_names", ()):
        return 0.0
    key = (problem.fingerprint(), objective, grid, penalty_rule()["version"])
    if key not in _MEMO:
        _MEMO[key] = penalty_terms(problem, objective, _best_feasible(problem, objective), grid=grid).weight
    return _MEMO[key]


def penalty_over_conditions(problem, objective: str, conditions: Sequence[dict[str, Any]],
                            optima: Sequence[float | None], *, grid: int = PENALTY_GRID) -> float:
    """The rule's weight pooled over ``conditions`` of ``problem`` (``problem.with_conditions(**c)`` each), with
    ``optima[i]`` the best feasible value at condition ``i`` (``None`` or NaN where it has none)."""
    if len(conditions) != len(optima):
        raise ValueError(f"conditions and optima must have the same length, got {len(conditions)} and {len(optima)}")
    if not getattr(problem, "constraint_names", ()):
        return 0.0
    return pool(penalty_terms(problem.with_conditions(**c), objective, best, grid=grid)
                for c, best in zip(conditions, optima)).weight


__all__ = ["PENALTY_FACTOR", "PENALTY_GRID", "PENALTY_RULE_VERSION", "PenaltyTerms", "exact_penalty", "grid_terms",
           "penalty_designs", "penalty_over_conditions", "penalty_rule", "penalty_terms", "pool"]
