"""The ``"codesign"`` problem: choose the passive seat and suspension ``(k_c, c_c, k_s, c_s)`` for the best
closed loop under the optimal active controller.

For a design ``x`` the plant is the control env's (:mod:`qcar_gym.control.plant`: the ride problem's model with the
seat Wk filter and an actuator force, sampled exactly every ``dt``); its sampled-data LQR (the DARE of the stage
cost ``l = a_w^2 + rho_sd (SD / (s_max / 3))^2 + rho_td (DTL / (1/3))^2 + rho_u (u / u_ref)^2``, the env's) is
optimal among all causal policies for the expected cost with full state feedback, and its average cost per step
is ``lqr_cost(x) = tr(S Qd)``: the objective. The metrics are the closed loop's stationary values at the sample
instants (``AW_seat``, ``SD_rms``, ``DTL``, the force's RMS ``u_rms``) and, for comparison, the passive car's
average stage cost ``passive_cost`` (``u = 0``). The ride constraints hold on the closed loop: ``rattle = 3 SD_rms -
s_max`` and ``road_holding = DTL - 1/3`` (``<= 0`` feasible).

Conditions as the ride problem's (driver mass, speed, road class); the road only scales every variance by its
density ``q`` (the Riccati solution does not depend on it), so one batch of conditions costs one batch.

>>> import qcar_gym
>>> prob = qcar_gym.make_problem("codesign")
>>> prob.evaluate(prob.classic["lower"])["lqr_cost"].shape
(1,)
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from qcar_gym.control.batched import dare, dlyap, sample_plants
from qcar_gym.control.plant import continuous_model
from qcar_gym.metrics.stationary import N0
from qcar_gym.model.params import PARAM_FIELDS, Params, make_params
from qcar_gym.model.roads import ISO8608_GD0, ISO8608Road
from qcar_gym.problems.quarter_car import QuarterCarProblem, params_overrides
from qcar_gym.problems.ride.problem import DTL_LIMIT, RideProblem, RideScenario
from qcar_gym.problems.store import NoFeasibleDesign
from qcar_gym.references.solver import CONSTRAINED_SOLVER_VERSION, ReferenceResult, constrained_metric_minimum

#: The actuators of the co-design problem (the semi-active damper is not linear: no LQR).
CODESIGN_ACTUATORS: tuple[str, ...] = ("suspension", "seat")
METRICS: tuple[str, ...] = ("lqr_cost", "passive_cost", "AW_seat", "SD_rms", "DTL", "u_rms")
UNITS = {"lqr_cost": "1", "passive_cost": "1", "AW_seat": "m/s^2", "SD_rms": "m", "DTL": "1", "u_rms": "N",
         "rattle": "m", "road_holding": "1"}
#: Version of the evaluator (enters the fingerprint).
CODESIGN_VERSION = 1


@dataclasses.dataclass(frozen=True)
class CodesignWeights:
    """The stage cost's weights and scales (the control env's defaults): ``rho_sd``, ``rho_td``, ``rho_u`` (> 0),
    the force scale ``u_ref`` [N] and the control period ``dt`` [s]."""

    rho_sd: float = 0.1
    rho_td: float = 0.1
    rho_u: float = 0.01
    u_ref: float = 1_000.0
    dt: float = 0.005

    def __post_init__(self) -> None:
        from qcar_gym.model.params import positive_finite

        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, positive_finite(f.name, getattr(self, f.name)))


class CodesignProblem(QuarterCarProblem):
    """Passive design for the LQR-controlled closed loop (see the module docstring)."""

    name = "codesign"
    metric_names = METRICS
    objective_names = ("lqr_cost", "AW_seat", "SD_rms", "DTL", "u_rms", "passive_cost")
    constraint_names = ("rattle", "road_holding")
    units = UNITS
    descriptions = {"rattle": "3 SD_rms - s_max, closed loop", "road_holding": "DTL - 1/3, closed loop",
                    "lqr_cost": "the LQR's average stage cost per step", "passive_cost": "u = 0 average stage cost"}
    costly_metrics = ()
    condition_space = RideProblem.condition_space

    def __init__(self, params: Params, scenario: RideScenario, actuator: str, weights: CodesignWeights):
        if actuator not in CODESIGN_ACTUATORS:
            raise ValueError(f"actuator must be one of {list(CODESIGN_ACTUATORS)} (the semi-active damper has no "
                             f"LQR), got {actuator!r}")
        self.params, self.scenario, self.actuator, self.weights = params, scenario, actuator, weights

    def __repr__(self) -> str:
        return f"CodesignProblem(actuator={self.actuator!r}, scenario={self.scenario!r}, weights={self.weights!r})"

    # Identity and conditions --------------------------------------------------------------------------------
    def _fingerprint_payload(self) -> dict:
        params = self.params.to_dict()
        for k in ("h", "T", "dt"):
            params[k] = None
        return {"problem": "codesign", "params": params, "scenario": self.scenario.to_dict(),
                "actuator": self.actuator, "weights": dataclasses.asdict(self.weights),
                "version": CODESIGN_VERSION, "solver": CONSTRAINED_SOLVER_VERSION}

    def to_config(self) -> dict:
        return {"actuator": self.actuator, **self.scenario.to_dict(), **dataclasses.asdict(self.weights),
                **params_overrides(self.params)}

    def describe(self) -> str:
        sc = self.scenario
        return (f"co-design problem: passive design under the LQR of the {self.actuator} actuator, ISO 8608 class "
                f"{sc.road_class} at {sc.speed:g} m/s, s_max {sc.s_max:g} m; closed-loop constraints "
                f"{', '.join(self.constraint_names)} <= 0")

    @property
    def conditions(self) -> dict[str, Any]:
        return {"m": self.params.m, "speed": self.scenario.speed, "road_class": self.scenario.road_class}

    def _with_conditions(self, conditions):
        params = self.params.replace(m=float(conditions["m"]))
        scenario = dataclasses.replace(self.scenario, road_class=str(conditions["road_class"]),
                                       speed=float(conditions["speed"]))
        return CodesignProblem(params, scenario, self.actuator, self.weights)

    def observed_road(self):
        return ISO8608Road(road_class=self.scenario.road_class, speed=self.scenario.speed)

    @property
    def passive(self) -> RideProblem:
        """The ride problem of the same vehicle and scenario (the passive car)."""
        return RideProblem(self.params, self.scenario)

    # Evaluation ---------------------------------------------------------------------------------------------
    def _evaluate(self, X, conditions, names) -> dict[str, np.ndarray]:
        n = X.shape[0]
        if conditions is None:
            m, q = np.full(n, self.params.m), np.full(n, self.scenario.q)
        else:
            gd0 = np.array([ISO8608_GD0[k] for k in conditions["road_class"]])
            m, q = conditions["m"], 2.0 * np.pi**2 * gd0 * N0**2 * conditions["speed"]
        w = self.weights
        model = continuous_model(self.params, X, m, self.actuator)
        Phi, Gamma, Qd = sample_plants(model.A, model.B_u, model.B_w, w.dt)  # Qd at unit road density
        out_w = np.array([1.0, w.rho_sd * (3.0 / self.scenario.s_max) ** 2, 9.0 * w.rho_td])
        C = model.outputs
        Q = np.einsum("bji,j,bjk->bik", C, out_w, C)
        r = w.rho_u / w.u_ref**2
        S, K = dare(Phi, Gamma, Q, r)
        F = Phi - Gamma[:, :, None] * K[:, None, :]
        P = dlyap(F, Qd)  # closed-loop covariance at unit density
        var = np.einsum("bji,bik,bjk->bj", C, P, C) * q[:, None]  # a_w, SD, DTL
        out = {"lqr_cost": np.einsum("bij,bji->b", S, Qd) * q, "AW_seat": np.sqrt(var[:, 0]),
               "SD_rms": np.sqrt(var[:, 1]), "DTL": np.sqrt(var[:, 2]),
               "u_rms": np.sqrt(np.einsum("bi,bij,bj->b", K, P, K) * q)}
        if names is None or "passive_cost" in names:
            P0 = dlyap(Phi, Qd)  # the passive car's stationary covariance
            out["passive_cost"] = np.einsum("bji,j,bik,bjk->b", C, out_w, P0, C) * q
        out["rattle"] = 3.0 * out["SD_rms"] - self.scenario.s_max
        out["road_holding"] = out["DTL"] - DTL_LIMIT
        return out

    # Reference optima ---------------------------------------------------------------------------------------
    def _solve_reference(self, objective: str) -> ReferenceResult:
        return self.solve_reference(objective)

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """The constrained reference solver on the closed loop, ignoring every memo."""
        key = self.canonical(name)
        fn = lambda X: self.values(X, None, (key, *self.constraint_names))  # noqa: E731 - the solver's metrics
        return constrained_metric_minimum(fn, key, self.constraint_names, self.bounds, **kwargs)

    @classmethod
    def report_section(cls, entries):
        """The default design table, titled for the comparison it makes: the passive optimum's passive cost, the
        LQR on the passive optimum (its ``lqr_cost``) and the co-design optimum (the reference row)."""
        from qcar_gym.problems.report_table import design_table

        _, _, table = design_table(entries)
        intro = ("Closed-loop stationary values under each design's LQR (sampled-data, the control env's stage "
                 "cost); passive_cost is the same design without control. The passive optimum row is the ride "
                 "problem's AW_seat optimum: its lqr_cost is the LQR on the passive optimum, the reference row the "
                 "co-design optimum.")
        return "Co-design problems: passive optimum, LQR on it, and the co-design optimum", intro, table

    def named_designs(self) -> dict[str, np.ndarray]:
        """The classic designs and the passive optimum (the ride problem's ``AW_seat`` reference at this
        condition), so the report sets the co-design optimum against the LQR on the passive optimum."""
        designs = dict(super().named_designs())
        try:
            designs["passive optimum (ride AW_seat)"] = self.passive.reference("AW_seat").x
        except NoFeasibleDesign:
            pass
        return designs


def make_codesign_problem(actuator: str = "suspension", road_class: str = "C", speed: float = 25.0,
                          s_max: float = 0.035, rho_sd: float = 0.1, rho_td: float = 0.1, rho_u: float = 0.01,
                          u_ref: float = 1_000.0, dt: float = 0.005, **overrides) -> CodesignProblem:
    """The co-design problem of an actuator (``"suspension"`` or ``"seat"``), a ride scenario, the stage cost's
    weights and any :class:`~qcar_gym.model.params.Params` field by keyword; ``ValueError`` naming a bad one."""
    unknown = sorted(set(overrides) - set(PARAM_FIELDS))
    if unknown:
        raise ValueError(f"unknown keyword(s) {unknown} for the codesign problem; allowed: actuator, road_class, "
                         f"speed, s_max, rho_sd, rho_td, rho_u, u_ref, dt and {list(PARAM_FIELDS)}")
    weights = CodesignWeights(rho_sd=rho_sd, rho_td=rho_td, rho_u=rho_u, u_ref=u_ref, dt=dt)
    return CodesignProblem(make_params("paper", **overrides), RideScenario(road_class, speed, s_max), actuator,
                           weights)


__all__ = ["CODESIGN_ACTUATORS", "CODESIGN_VERSION", "CodesignProblem", "CodesignWeights", "METRICS",
           "make_codesign_problem"]
