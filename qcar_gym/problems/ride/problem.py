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
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qcar_gym.metrics.iso2631 import comfort_labels
from qcar_gym.metrics.stationary import (N0, STATIONARY_METRICS, UNITS, road_velocity_density, scaled_metrics,
                                         stationary_metrics, unit_variances)
from qcar_gym.metrics.weighted import WeightedResponse, weighted_response
from qcar_gym.model.params import PARAM_FIELDS, Params, make_params
from qcar_gym.model.roads import ISO8608_GD0, ISO8608Road
from qcar_gym.problems.conditions import MASS_RANGE, ConditionSpace
from qcar_gym.problems.penalty import PENALTY_GRID
from qcar_gym.problems.quarter_car import QuarterCarProblem, params_overrides
from qcar_gym.references.solver import (CONSTRAINED_SOLVER_GRID, CONSTRAINED_SOLVER_VERSION, ReferenceResult,
                                        constrained_metric_minimum, unit_grid, unit_to_box)

#: Constraint names of the ride problem (``<= 0`` feasible), in the column order of ``constraint_function``.
RIDE_CONSTRAINTS: tuple[str, ...] = ("rattle", "road_holding")
#: Units of the constraint values.
CONSTRAINT_UNITS: dict[str, str] = {"rattle": "m", "road_holding": "1"}
#: ``road_holding = DTL - DTL_LIMIT``.
DTL_LIMIT = 1.0 / 3.0
#: What each constraint value and design fact is (``qcar evaluate``).
DESCRIPTIONS: dict[str, str] = {"rattle": "3 SD_rms - s_max", "road_holding": "DTL - 1/3",
                                "comfort": "ISO 2631-1 Annex C, from AW_seat"}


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

class RideProblem(QuarterCarProblem):
    """Seat-and-suspension design on a random road: stationary ISO 2631-1 comfort under two constraints.

    Attributes
    ----------
    params : Params
        Physical parameters and design box (the paper's preset unless overridden).
    scenario : RideScenario
        Road class, speed, working space.
    metric_names, objective_names
        ``AW_seat, AW_head, HA_rms, SMA_rms, SD_rms, TD_rms, DTL``; every metric is an objective.
    constraint_names
        ``("rattle", "road_holding")``.
    """

    name = "ride"
    metric_names = STATIONARY_METRICS
    objective_names = STATIONARY_METRICS
    constraint_names = RIDE_CONSTRAINTS
    units = {**UNITS, **CONSTRAINT_UNITS}
    front_pairs = (("AW_seat", "SD_rms"),)
    descriptions = DESCRIPTIONS
    condition_space = ConditionSpace("ride", ("m", "speed", "road_class"),
                                     (MASS_RANGE, (10.0, 35.0), ("A", "B", "C", "D", "E")), ("kg", "m/s", ""))

    def __init__(self, params: Params, scenario: RideScenario):
        self.params = params
        self.scenario = scenario

    def __repr__(self) -> str:
        return f"RideProblem(params={self.params!r}, scenario={self.scenario!r})"

    # Identity, configuration and conditions --------------------------------------------------------------------
    def _fingerprint_payload(self) -> dict:
        params = self.params.to_dict()
        for k in ("h", "T", "dt"):  # step height and time grid do not enter the stationary problem
            params[k] = None
        return {"problem": "ride", "params": params, "scenario": self.scenario.to_dict(),
                "solver": CONSTRAINED_SOLVER_VERSION}

    def to_config(self) -> dict:
        return {**self.scenario.to_dict(), **params_overrides(self.params)}

    def describe(self) -> str:
        sc = self.scenario
        return (f"ride problem: ISO 8608 class {sc.road_class} at {sc.speed:g} m/s, s_max {sc.s_max:g} m; "
                f"constraints {', '.join(self.constraint_names)} <= 0")

    @property
    def conditions(self) -> dict[str, Any]:
        """Driver mass ``m`` [kg], ``speed`` [m/s], ISO 8608 ``road_class``."""
        return {"m": self.params.m, "speed": self.scenario.speed, "road_class": self.scenario.road_class}

    def _with_conditions(self, conditions: dict[str, Any]) -> "RideProblem":
        params = self.params.replace(m=float(conditions["m"]))
        scenario = dataclasses.replace(self.scenario, road_class=str(conditions["road_class"]),
                                       speed=float(conditions["speed"]))
        return RideProblem(params, scenario)

    def observed_road(self):
        """A stationary ISO 8608 road of the scenario's class and speed (``s_max`` is not observed)."""
        return ISO8608Road(road_class=self.scenario.road_class, speed=self.scenario.speed)

    # Evaluation ---------------------------------------------------------------------------------------------
    def _evaluate(self, X, conditions, names) -> dict[str, np.ndarray]:
        if conditions is None:
            unit = _grid_unit_variances(self.params, X)
            if unit is None:
                unit = unit_variances(self.params, X)
            m = scaled_metrics(self.params, unit, self.scenario.q)
        else:
            # road class and speed only scale the road-velocity density: one q per row
            gd0 = np.array([ISO8608_GD0[k] for k in conditions["road_class"]])
            q = 2.0 * np.pi**2 * gd0 * N0**2 * conditions["speed"]
            m = stationary_metrics(self.params, X, q, conditions["m"])
        m["rattle"] = 3.0 * m["SD_rms"] - self.scenario.s_max
        m["road_holding"] = m["DTL"] - DTL_LIMIT
        return m

    metrics = QuarterCarProblem.evaluate

    def comfort(self, X) -> list[tuple[str, ...]]:
        """ISO 2631-1 Annex C comfort labels of each design's ``AW_seat`` (every label that applies)."""
        return [comfort_labels(float(a)) for a in self.values(X, None, ("AW_seat",))["AW_seat"]]

    def design_facts(self, x) -> dict[str, Any]:
        """``{"comfort": [...]}``: every ISO 2631-1 Annex C comfort label of the design's ``AW_seat``."""
        return {"comfort": list(self.comfort(x)[0])}

    @classmethod
    def report_section(cls, entries):
        """Comfort, constraints and labels of the ride problems (:func:`qcar_gym.problems.ride.report.ride_section`)."""
        from qcar_gym.problems.ride.report import ride_section

        return ride_section(entries)

    def response(self, X, *, seed: int = 0) -> WeightedResponse:
        """Sampled response on one seeded ISO 8608 road of the scenario's class and speed (``params.t``, exact
        first-order-hold simulation) with the exact Wk-weighted seat and head accelerations
        (:func:`qcar_gym.metrics.weighted.weighted_response`; ``.metrics()`` gives AW, VDV, MTVV). The record starts
        at rest and lasts ``params.T`` (override ``T=``, ``dt=`` when making the problem); the road is
        :class:`~qcar_gym.model.roads.ISO8608Road` (a sum of cosines over 0.011-2.83 cycle/m), so its AW estimates
        the stationary ``AW_seat`` only up to that band limit, the start-up transient and the record's length."""
        road = ISO8608Road(road_class=self.scenario.road_class, speed=self.scenario.speed, seed=seed)
        return weighted_response(self.params, self.validate(X), road.profile(self.params.t, self.params.h))

    # Reference optima ---------------------------------------------------------------------------------------
    def _solve_reference(self, objective: str) -> ReferenceResult:
        """The best FEASIBLE design (:func:`qcar_gym.references.solver.constrained_reference_minimum`)."""
        return self.solve_reference(objective)

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """Run the constrained reference solver now, ignoring every memo (keywords: the solver's, e.g. ``grid=``)."""
        fn = lambda X: self.values(X)  # noqa: E731 - the solver's batched metrics
        return constrained_metric_minimum(fn, self.canonical(name), self.constraint_names, self.bounds, **kwargs)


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
