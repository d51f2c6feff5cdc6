"""The "ride" design problem: seat and suspension on an ISO 8608 random road, ISO 2631-1 comfort, constrained.

Minimise a stationary ride metric (default ``AW_seat``, the Wk-weighted RMS seat acceleration) over the paper's
design box subject to the rattle-space and road-holding constraints (``g <= 0`` feasible):

* ``rattle = 3 SD_rms - s_max``  (3-sigma suspension travel inside the working space ``s_max`` [m])
* ``road_holding = DTL - 1/3``   (3-sigma dynamic tyre load below the static load: the tyre keeps contact)

The metrics are exact stationary RMS values (:mod:`qcar_gym.metrics.stationary`).

>>> import qcar_gym
>>> prob = qcar_gym.make_problem("ride")
>>> m = prob.evaluate(prob.classic["lower"])
>>> round(float(m["AW_seat"][0]), 3)
0.47
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from qcar_gym.metrics.iso2631 import comfort_labels
from qcar_gym.model.state_space import as_designs
from qcar_gym.model.params import DESIGN_NAMES, PARAM_FIELDS, Params, ParamsDesignBox, make_params
from qcar_gym.problems.paper.problem import known_reference, remember_reference
from qcar_gym.problems.penalty import PENALTY_GRID, exact_penalty
from qcar_gym.references.solver import (CONSTRAINED_SOLVER_GRID, CONSTRAINED_SOLVER_VERSION, ReferenceResult,
                        constrained_metric_minimum, unit_grid, unit_to_box)
from qcar_gym.model.roads import ISO8608_GD0, ISO8608Road
from qcar_gym.metrics.stationary import (N0, STATIONARY_METRICS, UNITS, road_velocity_density, scaled_metrics, stationary_metrics,
                         unit_variances)
from qcar_gym.metrics.weighted import WeightedResponse, weighted_response

#: Constraint names of the ride problem (``<= 0`` feasible), in the column order of ``constraint_function``.
RIDE_CONSTRAINTS: tuple[str, ...] = ("rattle", "road_holding")
#: Units of the constraint values.
CONSTRAINT_UNITS: dict[str, str] = {"rattle": "m", "road_holding": "1"}
#: ``road_holding = DTL - DTL_LIMIT``.
DTL_LIMIT = 1.0 / 3.0


@dataclass(frozen=True)
class RideScenario:
    """The random-road scenario: ISO 8608 ``road_class`` (A-H), driving ``speed`` [m/s] and the suspension
    working space ``s_max`` [m] of the rattle constraint."""

    road_class: str = "C"
    speed: float = 25.0
    s_max: float = 0.035

    def __post_init__(self) -> None:
        if not isinstance(self.road_class, str) or self.road_class not in ISO8608_GD0:
            raise ValueError(f"road_class must be one of {sorted(ISO8608_GD0)} (ISO 8608), got {self.road_class!r}")
        for name in ("speed", "s_max"):
            value = getattr(self, name)
            unit = "m/s" if name == "speed" else "m"
            bad = isinstance(value, (bool, np.bool_, str, bytes))
            try:
                v = float(value)
            except (TypeError, ValueError):
                bad = True
            if bad or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0 [{unit}], got {value!r}")
            object.__setattr__(self, name, v)

    @property
    def q(self) -> float:
        """Two-sided spectral density of the road velocity [m^2/s]."""
        return road_velocity_density(self.road_class, self.speed)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


SCENARIO_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RideScenario))

class RideProblem(ParamsDesignBox):
    """Seat-and-suspension design on a random road: stationary ISO 2631-1 comfort under two constraints.

    Attributes
    ----------
    params : Params
        Physical parameters and design box (the paper's preset unless overridden).
    scenario : RideScenario
        Road class, speed, working space.
    names, bounds, classic
        As for the paper problem.
    metric_names, objective_names
        ``AW_seat, AW_head, HA_rms, SMA_rms, SD_rms, TD_rms, DTL``; every metric is an objective.
    constraint_names
        ``("rattle", "road_holding")``.
    units
        Unit of every metric and constraint value.
    """

    names = DESIGN_NAMES
    metric_names: tuple[str, ...] = STATIONARY_METRICS
    objective_names: tuple[str, ...] = STATIONARY_METRICS
    constraint_names: tuple[str, ...] = RIDE_CONSTRAINTS
    units: dict[str, str] = {**UNITS, **CONSTRAINT_UNITS}
    #: Registry name; its conditions (``m``, ``speed``, ``road_class``) are :func:`qcar_gym.condition_space` ``("ride")``.
    problem_name: str = "ride"

    def __init__(self, params: Params, scenario: RideScenario):
        self.params = params
        self.scenario = scenario
        # one-entry cache (designs, values, per-row conditions): f and g of one batch in one pass
        self._last: tuple[np.ndarray, dict, dict | None] | None = None

    def __repr__(self) -> str:
        return f"RideProblem(params={self.params!r}, scenario={self.scenario!r})"

    # Conditions ---------------------------------------------------------------------------------
    @property
    def conditions(self) -> dict:
        """This problem's condition values: driver mass ``m`` [kg], ``speed`` [m/s], ISO 8608 ``road_class``."""
        return {"m": self.params.m, "speed": self.scenario.speed, "road_class": self.scenario.road_class}

    def with_conditions(self, **conditions) -> "RideProblem":
        """The same problem (working space, other parameters) at another condition, e.g.
        ``with_conditions(m=80.0, road_class="B")`` (checked against :func:`qcar_gym.condition_space` ``("ride")``)."""
        from qcar_gym.problems.conditions import condition_space

        c = condition_space(self.problem_name).check(conditions, 1)
        params = self.params.replace(m=float(c["m"][0])) if "m" in c else self.params
        scenario = dataclasses.replace(self.scenario, **{k: (str(v[0]) if k == "road_class" else float(v[0]))
                                                         for k, v in c.items() if k != "m"})
        return RideProblem(params, scenario)

    # Evaluation ---------------------------------------------------------------------------------
    def _all(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """Metrics and constraint values of ``X`` in one pass; the last batch is kept, so ``f(X)`` then
        ``g(X)`` on the same designs (and conditions) costs one evaluation."""
        from qcar_gym.problems.conditions import per_row

        X = as_designs(X, self.params)
        c = per_row(self, conditions, X.shape[0])
        last = self._last
        if last is not None and last[0].shape == X.shape and np.array_equal(last[0], X) and _same(last[2], c):
            return last[1]
        if c is None:
            unit = _grid_unit_variances(self.params, X)
            if unit is None:
                unit = unit_variances(self.params, X)
            m = scaled_metrics(self.params, unit, self.scenario.q)
        else:
            # road class and speed only scale the road-velocity density: one q per row
            gd0 = np.array([ISO8608_GD0[k] for k in c["road_class"]])
            q = 2.0 * np.pi**2 * gd0 * N0**2 * c["speed"]
            m = stationary_metrics(self.params, X, q, c["m"])
        m["rattle"] = 3.0 * m["SD_rms"] - self.scenario.s_max
        m["road_holding"] = m["DTL"] - DTL_LIMIT
        for v in m.values():
            v.setflags(write=False)
        self._last = (X.copy(), m, c)
        return m

    def evaluate(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """Every metric of :attr:`metric_names` for designs ``X`` (n, 4) or (4,), each an (n,) array (units in
        :attr:`units`). ``conditions``: optional per-row conditions ``{"m": (n,), "speed": (n,), "road_class":
        (n,)}`` (any subset, scalars broadcast, the rest this problem's own), row ``i`` evaluated at condition
        ``i`` in one batched call. Raises ``ValueError`` on a wrong shape, non-finite values, a design outside the
        box or a condition outside its range."""
        m = self._all(X, conditions)
        return {k: m[k].copy() for k in self.metric_names}

    metrics = evaluate

    def constraints(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """``{"rattle": (n,), "road_holding": (n,)}`` [m, 1]; ``<= 0`` is feasible (per-row ``conditions`` as in
        :meth:`evaluate`)."""
        m = self._all(X, conditions)
        return {k: m[k].copy() for k in self.constraint_names}

    def constraint_function(self) -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``g(X, conditions=None) -> (n, 2)``, columns ``rattle, road_holding``, ``<= 0`` feasible."""
        return lambda X, conditions=None: np.column_stack([self._all(X, conditions)[k] for k in self.constraint_names])

    def violation(self, X, conditions: dict | None = None) -> np.ndarray:
        """Total violation ``sum_j max(g_j, 0)`` (n,) (mixed units: metres and a load ratio)."""
        return np.maximum(self.constraint_function()(X, conditions), 0.0).sum(axis=1)

    def objective(self, name: str = "AW_seat") -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``f(X, conditions=None) -> (n,)`` of one metric (per-row ``conditions`` as in :meth:`evaluate`)."""
        key = self._key(name)
        return lambda X, conditions=None: self._all(X, conditions)[key].copy()

    def objectives(self, names) -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``F(X, conditions=None) -> (n, k)``, the named metrics as columns (one pass)."""
        keys = [self._key(n) for n in _names_list(names)]
        return lambda X, conditions=None: np.column_stack([self._all(X, conditions)[k] for k in keys])

    def _key(self, name: str) -> str:
        if name not in self.objective_names:
            raise ValueError(f"unknown objective {name!r} for the ride problem; available: {list(self.objective_names)}")
        return name

    def comfort(self, X) -> list[tuple[str, ...]]:
        """ISO 2631-1 Annex C comfort labels of each design's ``AW_seat`` (every label that applies)."""
        return [comfort_labels(float(a)) for a in self._all(X)["AW_seat"]]

    def response(self, X, *, seed: int = 0) -> WeightedResponse:
        """Sampled response on one seeded ISO 8608 road of the scenario's class and speed (``params.t``, exact
        first-order-hold simulation) with the exact Wk-weighted seat and head accelerations
        (:func:`qcar_gym.metrics.weighted.weighted_response`; ``.metrics()`` gives AW, VDV, MTVV). The record starts at
        rest and lasts ``params.T`` (override ``T=``, ``dt=`` when making the problem); the road is
        :class:`~qcar_gym.model.roads.ISO8608Road` (a sum of cosines over 0.011-2.83 cycle/m), so its AW estimates the
        stationary ``AW_seat`` only up to that band limit, the start-up transient and the record's finite length."""
        X = as_designs(X, self.params)
        road = ISO8608Road(road_class=self.scenario.road_class, speed=self.scenario.speed, seed=seed)
        return weighted_response(self.params, X, road.profile(self.params.t, self.params.h))

    # Reference optima ---------------------------------------------------------------------------
    def reference(self, name: str = "AW_seat") -> ReferenceResult:
        """Best FEASIBLE design of one objective (deterministic; :func:`qcar_gym.references.solver.
        constrained_reference_minimum`), solved once per problem fingerprint in this process (or taken from
        references imported with :func:`qcar_gym.problems.paper.problem.import_references`). ``AW_seat`` at one of the shipped
        dataset's 150 conditions (same fingerprint: parameters, condition and solver version) is that row's
        design, as :func:`qcar_gym.reference_for` gives it; a row without a feasible design raises ``ValueError``
        as the solver does."""
        key = self._key(name)
        res = known_reference(self.fingerprint(), key)  # solved before, or imported (import_references)
        if res is None:
            from qcar_gym.problems.conditions import _shipped_reference  # the shipped dataset's row, or None

            shipped = _shipped_reference(self, key)
            res = remember_reference(self.fingerprint(), key, shipped if shipped is not None
                                     else self.solve_reference(key))
        return res

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """Run the constrained reference solver now, ignoring the memo."""
        return constrained_metric_minimum(self._all, self._key(name), self.constraint_names, self.bounds, **kwargs)

    def default_penalty(self, name: str = "AW_seat") -> float:
        """The env's default weight ``P`` of the total violation in ``f + P v`` for objective ``name``: the
        project's one exact-penalty rule (:func:`qcar_gym.problems.penalty.exact_penalty`) at this problem's condition,
        ``P = 10 max(r, s)`` over a 7^4 grid of the box with ``r`` the largest ``(f* - f(x)) / v(x)`` over its
        infeasible designs (``f*`` the best feasible value, :meth:`reference`) and ``s = (max f - min f) / max v``.
        With ``P > r`` no infeasible grid design scores better than the constrained optimum; see
        :mod:`qcar_gym.problems.penalty`. Units: objective per unit violation. Memoised per problem and objective."""
        return exact_penalty(self, self._key(name))

    def fingerprint(self) -> str:
        """Hash of parameters, scenario and solver version (the memo key)."""
        return self._fingerprint

    @functools.cached_property
    def _fingerprint(self) -> str:
        params = self.params.to_dict()
        for k in ("h", "T", "dt"):  # step height and time grid do not enter the stationary problem
            params[k] = None
        payload = json.dumps({"problem": "ride", "params": params, "scenario": self.scenario.to_dict(),
                              "solver": CONSTRAINED_SOLVER_VERSION}, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


#: Full-factorial grids of the box whose unit-density variances are kept per parameter set (driver mass
#: included) for the life of the process: the constrained reference solver's and the exact-penalty rule's. Road
#: class and speed only scale the variances (:func:`qcar_gym.metrics.stationary.unit_variances`), so every condition with
#: the same parameters reuses them: a reference solve costs its polish only, a dataset of many roads per mass one
#: grid per mass.
CACHED_GRIDS: tuple[int, ...] = (CONSTRAINED_SOLVER_GRID, PENALTY_GRID)


@functools.lru_cache(maxsize=8)
def _grid_designs(bounds: tuple[tuple[float, float], ...], grid: int) -> np.ndarray:
    X = unit_to_box(unit_grid(len(bounds), grid), np.asarray(bounds, dtype=float))
    X.setflags(write=False)
    return X


@functools.lru_cache(maxsize=64)  # 64 parameter sets x 6 561 designs x 6 variances: 20 MB at most
def _grid_variances(params: Params, grid: int) -> dict[str, np.ndarray]:
    var = unit_variances(params, np.array(_grid_designs(params.bounds, grid)))
    for v in var.values():
        v.setflags(write=False)
    return var


def clear_grid_cache() -> None:
    """Forget the kept grid variances (:data:`CACHED_GRIDS`; for timings and memory)."""
    _grid_designs.cache_clear()
    _grid_variances.cache_clear()


def _grid_unit_variances(params: Params, X: np.ndarray) -> dict[str, np.ndarray] | None:
    """The kept unit-density variances when ``X`` (validated) is one of :data:`CACHED_GRIDS` of ``params``' box, in
    its order; else ``None``."""
    for grid in CACHED_GRIDS:
        if X.shape[0] == grid ** X.shape[1] and np.array_equal(X, _grid_designs(params.bounds, grid)):
            return _grid_variances(params, grid)
    return None


def _same(a: dict | None, b: dict | None) -> bool:
    """Whether two per-row condition dicts (or ``None``) are equal."""
    if a is None or b is None:
        return a is None and b is None
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def _names_list(names) -> list[str]:
    if isinstance(names, str):
        return [names]
    out = list(names)
    if not out:
        raise ValueError("names must name at least one objective, got an empty sequence")
    return out


def make_ride_problem(road_class: str = "C", speed: float = 25.0, s_max: float = 0.035, **overrides) -> RideProblem:
    """The ride problem of a scenario, with any :class:`~qcar_gym.model.params.Params` field overridden by keyword.

    Raises ``ValueError`` for an unknown road class, ``speed`` or ``s_max`` not finite and > 0, or an unknown
    keyword (naming the allowed ones).
    """
    unknown = sorted(set(overrides) - set(PARAM_FIELDS))
    if unknown:
        raise ValueError(f"unknown keyword(s) {unknown} for the ride problem; allowed: "
                         f"{list(SCENARIO_FIELDS) + list(PARAM_FIELDS)}")
    scenario = RideScenario(road_class=road_class, speed=speed, s_max=s_max)
    return RideProblem(make_params("paper", **overrides), scenario)


__all__ = ["CACHED_GRIDS", "CONSTRAINT_UNITS", "DTL_LIMIT", "RIDE_CONSTRAINTS", "RideProblem", "RideScenario",
           "clear_grid_cache", "make_ride_problem"]
