"""The seat/suspension control task's configuration and its exactly discretised plant, batched.

:class:`ControlSetup` validates every keyword of ``qcar_gym/SeatSuspensionControl-v0`` once (the env, its vector
env, the references and the baselines share it) and builds :class:`DiscretePlant` s: the model of
:mod:`qcar_gym.control.plant` sampled every ``dt`` with the force held (zero-order hold) and the road velocity
white with the ride problem's two-sided density ``q = 2 pi^2 G_d(n0) n0^2 v``, so that

    ``x_{k+1} = Phi x_k + Gamma u_k + e_k``,   ``e_k ~ N(0, Qd)`` independent,

with ``Phi = e^{A dt}``, ``Gamma = int_0^dt e^{A s} ds B_u`` and ``Qd`` from Van Loan's method: exact at the
sample instants (no integration error). The stage cost at each instant is

    ``l(x_k, u_k) = a_w^2 + rho_sd (SD / (s_max / 3))^2 + rho_td (DTL / (1 / 3))^2 + rho_u (u / u_ref)^2``

``= x^T Q x + r u^2``. Semi-active: the damper coefficient ``c_k`` in ``[c_min, c_max]`` replaces ``c_s``; the
plant keeps the design's ``c_s`` as the damper's continuous part and the force beyond it,
``u_k = -(c_k - c_s) (z_s' - z_u')_k``, is the held input, so the damper's force at each sample instant is
exactly ``-c_k (z_s' - z_u')_k``, the plant stays linear in ``u`` and ``c_k = c_s`` is the passive car.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from qcar_gym.control.plant import (check_actuator, continuous_model, covariance_factor,
                                    dropped_fraction, numerical_rank, stationary_covariance, van_loan_noise,
                                    zoh_matrices)
from qcar_gym.metrics.stationary import road_velocity_density
from qcar_gym.model.params import Params, make_params, positive_finite
from qcar_gym.model.state_space import IS, IU, as_designs

#: Observation kinds, the first the default.
OBSERVATIONS: tuple[str, ...] = ("state", "sensors")
#: Default actuator force limit ``u_max`` [N] per actuator (semi-active: none, the damper range limits it).
DEFAULT_U_MAX: dict[str, float] = {"suspension": 2_000.0, "seat": 500.0}
#: Default sensor noise standard deviations: body and seat acceleration [m/s^2], ``SD`` [m], ``SD`` rate [m/s].
DEFAULT_SENSOR_NOISE: tuple[float, float, float, float] = (0.05, 0.05, 5e-4, 0.01)
#: Default semi-active damper range ``(c_min, c_max)`` [N s/m]: it holds the design box's 490-1 470 N s/m.
DEFAULT_DAMPER_RANGE: tuple[float, float] = (250.0, 3_000.0)
#: Eigenvalues of ``Qd`` below this fraction of its largest are dropped from the noise factor (float64 noise).
NOISE_RTOL = 1e-15
#: A plant whose noise factor would drop more than this fraction is refused (:meth:`ControlSetup.plant`).
NOISE_DROP_LIMIT = 1e-12


@dataclass(frozen=True)
class DiscretePlant:
    """``b`` exactly sampled plants with their stage cost (leading axis: one row per (design, condition)).

    Attributes
    ----------
    Phi : (b, 16, 16); Gamma : (b, 16) [per N]
        ``x_{k+1} = Phi x_k + Gamma u_k + e_k``.
    Qd : (b, 16, 16); noise : (b, 16, r)
        Covariance of ``e_k`` and a factor ``noise noise^T = Qd`` (``r`` from :data:`NOISE_RTOL`).
    P0 : (b, 16, 16); P0_factor : (b, 16, 16)
        Stationary covariance of the passive car (``u = 0``) and a factor of it: the episodes' initial law.
    outputs : (b, 3, 16); Q : (b, 16, 16); r : float
        Rows of ``a_w, SD, DTL`` and the stage cost ``x^T Q x + r u^2``.
    sensors : (b, 4, 16); sensor_feedthrough : (b, 4)
        Noise-free sensors ``sensors @ x + sensor_feedthrough * u`` (:data:`~qcar_gym.control.plant.SENSOR_NAMES`).
    designs : (b, 4); m, speed, q : (b,); road_class : (b,) str; dt : float
        Each row's design, driver mass [kg], speed [m/s], road-velocity density [m^2/s], ISO 8608 class; period [s].
    """

    Phi: np.ndarray
    Gamma: np.ndarray
    Qd: np.ndarray
    noise: np.ndarray
    P0: np.ndarray
    P0_factor: np.ndarray
    outputs: np.ndarray
    Q: np.ndarray
    r: float
    sensors: np.ndarray
    sensor_feedthrough: np.ndarray
    designs: np.ndarray
    m: np.ndarray
    speed: np.ndarray
    q: np.ndarray
    road_class: np.ndarray
    dt: float

    @property
    def size(self) -> int:
        """Number of rows ``b``."""
        return self.Phi.shape[0]

    @property
    def c_s(self) -> np.ndarray:
        """Each row's suspension damping ``c_s`` [N s/m] ``(b,)``."""
        return self.designs[:, 3]


def _check_weight(name: str, value) -> float:
    return positive_finite(name, value)


@dataclass(frozen=True)
class ControlSetup:
    """Validated configuration of the control task (every keyword of the env; see ``docs/control.md``).

    Parameters
    ----------
    actuator : {"suspension", "seat", "semi-active"}
    observation : {"state", "sensors"}
    m, road_class, speed, s_max : float, str, float, float
        Driver mass [kg], ISO 8608 class, speed [m/s], working space [m]: the nominal condition (ride problem's).
    design : array-like (4,) or None
        Passive ``(k_c, c_c, k_s, c_s)`` inside ``params``' box; ``None``: the ride problem's ``AW_seat`` reference
        optimum at the nominal condition (raises ``ValueError`` where it has no feasible design).
    dt : float
        Control period [s]. ``T`` : int, episode length [steps].
    rho_sd, rho_td, rho_u, u_ref : float
        Stage-cost weights (> 0) and force scale [N].
    u_max : float or None
        Force of action 1 [N] (default :data:`DEFAULT_U_MAX`); not used by the semi-active actuator.
    c_min, c_max : float
        Semi-active damper range [N s/m], ``0 < c_min <= c_s <= c_max``.
    sensor_noise : 4 floats (> 0)
        Standard deviations of the sensors' white noise (:data:`DEFAULT_SENSOR_NOISE`).
    condition_distribution : ConditionSpace or None
        The ride problem's condition space (or a restriction) to draw ``(m, speed, road_class)`` per episode.
    params : Params or None
        Vehicle parameters (default the paper preset); its ``m`` is replaced by ``m``.

    Raises
    ------
    ValueError
        Naming the field, the value and what is allowed, for any bad keyword.
    """

    actuator: str = "suspension"
    observation: str = "state"
    m: float = 65.0
    road_class: str = "C"
    speed: float = 25.0
    s_max: float = 0.035
    design: tuple | None = None
    dt: float = 0.005
    T: int = 2000
    rho_sd: float = 0.1
    rho_td: float = 0.1
    rho_u: float = 0.01
    u_ref: float = 1_000.0
    u_max: float | None = None
    c_min: float = DEFAULT_DAMPER_RANGE[0]
    c_max: float = DEFAULT_DAMPER_RANGE[1]
    sensor_noise: tuple = DEFAULT_SENSOR_NOISE
    condition_distribution: object = None
    params: Params | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        from qcar_gym.problems.conditions import ConditionSpace
        from qcar_gym.problems.ride.problem import RideProblem, make_ride_problem

        check_actuator(self.actuator)
        if not isinstance(self.observation, str) or self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {list(OBSERVATIONS)}, got {self.observation!r}")
        for name in ("dt", "rho_sd", "rho_td", "rho_u", "u_ref", "c_min", "c_max"):
            object.__setattr__(self, name, _check_weight(name, getattr(self, name)))
        if isinstance(self.T, (bool, np.bool_)) or not isinstance(self.T, (int, np.integer)) or self.T < 1:
            raise ValueError(f"T must be a positive integer number of steps, got {self.T!r}")
        object.__setattr__(self, "T", int(self.T))
        u_max = DEFAULT_U_MAX.get(self.actuator, math.inf) if self.u_max is None else self.u_max
        if self.actuator != "semi-active":
            u_max = _check_weight("u_max", u_max)
        elif self.u_max is not None:
            raise ValueError(f"u_max is not used by the semi-active actuator (its force is limited by c_min, c_max), "
                             f"got u_max={self.u_max!r}")
        object.__setattr__(self, "u_max", float(u_max))
        if not self.c_min < self.c_max:
            raise ValueError(f"c_min must be < c_max [N s/m], got c_min={self.c_min!r}, c_max={self.c_max!r}")
        noise = tuple(self.sensor_noise) if isinstance(self.sensor_noise, (tuple, list, np.ndarray)) else None
        if noise is None or len(noise) != 4:
            raise ValueError(f"sensor_noise must be 4 standard deviations (a_body [m/s^2], a_seat [m/s^2], SD [m], "
                             f"SD_rate [m/s]), got {self.sensor_noise!r}")
        object.__setattr__(self, "sensor_noise", tuple(_check_weight(f"sensor_noise[{i}]", v)
                                                       for i, v in enumerate(noise)))
        if self.condition_distribution is not None and not (
                isinstance(self.condition_distribution, ConditionSpace)
                and self.condition_distribution.names == RideProblem.condition_space.names):
            raise ValueError("condition_distribution must be the ride problem's ConditionSpace "
                             "(qcar_gym.condition_space('ride') or a restriction of it) or None, "
                             f"got {self.condition_distribution!r}")
        if self.params is not None and not isinstance(self.params, Params):
            raise ValueError(f"params must be a qcar_gym Params or None, got {self.params!r}")
        base = make_params() if self.params is None else self.params
        overrides = {f.name: getattr(base, f.name) for f in dataclasses.fields(Params)}
        overrides["m"] = self.m  # validated by Params (finite, > 0)
        prob = make_ride_problem(self.road_class, self.speed, self.s_max, **overrides)  # validates the condition
        object.__setattr__(self, "m", prob.params.m)
        object.__setattr__(self, "speed", prob.scenario.speed)
        object.__setattr__(self, "s_max", prob.scenario.s_max)
        object.__setattr__(self, "params", prob.params)
        x = prob.reference("AW_seat").x if self.design is None else as_designs(self.design, prob.params)[0]
        object.__setattr__(self, "design", tuple(float(v) for v in x))
        if self.actuator == "semi-active" and not self.c_min <= self.design[3] <= self.c_max:
            raise ValueError(f"the design's c_s={self.design[3]!r} N s/m must lie in the damper range "
                             f"[c_min, c_max] = [{self.c_min!r}, {self.c_max!r}] of the semi-active actuator")

    # Derived ------------------------------------------------------------------------------------
    @property
    def problem(self):
        """The ride problem (:class:`~qcar_gym.problems.ride.problem.RideProblem`) at the nominal condition."""
        from qcar_gym.problems.ride.problem import RideProblem, RideScenario

        return RideProblem(self.params, RideScenario(self.road_class, self.speed, self.s_max))

    @property
    def output_weights(self) -> np.ndarray:
        """Weights ``(3,)`` of ``a_w^2, SD^2, DTL^2`` in the stage cost: ``(1, rho_sd (3 / s_max)^2, 9 rho_td)``."""
        return np.array([1.0, self.rho_sd * (3.0 / self.s_max) ** 2, 9.0 * self.rho_td])

    @property
    def force_weight(self) -> float:
        """``r = rho_u / u_ref^2`` [1/N^2] of ``r u^2``."""
        return self.rho_u / self.u_ref**2

    @property
    def semi_active(self) -> bool:
        return self.actuator == "semi-active"

    def plant(self, conditions: dict | None = None, designs=None) -> DiscretePlant:
        """Exactly sampled plants, one row per condition/design (the nominal ones where not given).

        Parameters
        ----------
        conditions : dict or None
            ``{"m": (b,), "speed": (b,), "road_class": (b,)}``, any subset, scalars broadcast, checked against
            :func:`qcar_gym.condition_space` ``("ride")``; the rest the nominal condition.
        designs : array-like (b, 4) or (4,), optional
            Passive designs inside the box (default :attr:`design`).
        """
        from qcar_gym.problems.registry import condition_space

        X = None if designs is None else as_designs(designs, self.params)
        b = None if X is None else X.shape[0]
        c = condition_space("ride").check(dict(conditions or {}), b)
        b = next(iter(c.values())).shape[0] if c else (1 if X is None else X.shape[0])
        X = np.tile(np.asarray(self.design), (b, 1)) if X is None else X
        if X.shape[0] != b:
            raise ValueError(f"designs must have one row per condition ({b}), got {X.shape[0]}")
        if self.semi_active and ((X[:, 3] < self.c_min) | (X[:, 3] > self.c_max)).any():
            raise ValueError(f"every design's c_s must lie in [c_min, c_max] = [{self.c_min!r}, {self.c_max!r}] "
                             f"N s/m for the semi-active actuator, got {X[:, 3].tolist()!r}")
        m = c.get("m", np.full(b, self.m))
        speed = c.get("speed", np.full(b, self.speed))
        road = c.get("road_class", np.full(b, self.road_class))
        q = np.array([road_velocity_density(str(k), float(v)) for k, v in zip(road, speed)])
        model = continuous_model(self.params, X, m, self.actuator)
        Phi, Gamma = zoh_matrices(model.A, model.B_u, self.dt)
        Qd = van_loan_noise(model.A, model.B_w, self.dt) * q[:, None, None]
        P0 = stationary_covariance(model.A, model.B_w) * q[:, None, None]
        rank = self.noise_rank
        lost = dropped_fraction(Qd, rank)
        if lost > NOISE_DROP_LIMIT:
            raise ValueError(f"the road noise of these conditions needs a factor of rank > {rank} (a rank-{rank} "
                             f"factor drops {lost:.3g} of its largest eigenvalue); build the env at one of them")
        w = self.output_weights
        Q = np.einsum("bji,j,bjk->bik", model.outputs, w, model.outputs)
        return DiscretePlant(Phi=Phi, Gamma=Gamma, Qd=Qd, noise=covariance_factor(Qd, rank), P0=P0,
                             P0_factor=covariance_factor(P0), outputs=model.outputs, Q=0.5 * (Q + np.swapaxes(Q, 1, 2)),
                             r=self.force_weight, sensors=model.sensors, sensor_feedthrough=model.sensor_feedthrough,
                             designs=X, m=m, speed=speed, q=q, road_class=np.asarray(road, dtype=str), dt=self.dt)

    @functools.cached_property
    def nominal_plant(self) -> DiscretePlant:
        """The plant of the nominal condition and design (one row)."""
        return self.plant()

    @functools.cached_property
    def noise_rank(self) -> int:
        """Columns ``r`` of every noise factor of this setup: the numerical rank (:data:`NOISE_RTOL`) of the
        nominal plant's ``Qd`` (the road density only scales ``Qd``)."""
        model = continuous_model(self.params, np.asarray(self.design)[None], np.array([self.m]), self.actuator)
        return numerical_rank(van_loan_noise(model.A, model.B_w, self.dt), NOISE_RTOL)

    @functools.cached_property
    def state_scale(self) -> np.ndarray:
        """Passive stationary RMS ``(16,)`` of each state at the nominal condition (the ``"state"`` observation's
        scale)."""
        return np.sqrt(np.diagonal(self.nominal_plant.P0[0]))

    @functools.cached_property
    def sensor_scale(self) -> np.ndarray:
        """Passive stationary RMS ``(4,)`` of each noise-free sensor at the nominal condition."""
        C = self.nominal_plant.sensors[0]
        return np.sqrt(np.einsum("ij,jk,ik->i", C, self.nominal_plant.P0[0], C))

    def forces(self, actions: np.ndarray, x: np.ndarray, c_s: np.ndarray | float) -> np.ndarray:
        """The held input ``u`` [N] ``(n,)`` of validated actions ``(n,)`` in ``[-1, 1]`` at states ``x``
        ``(n, 16)``: ``u_max a`` (active), or ``-(c - c_s) (z_s' - z_u')`` with ``c = c_min + (a + 1) / 2
        (c_max - c_min)`` (semi-active; ``c_s`` each row's or one design damping)."""
        if not self.semi_active:
            return actions * self.u_max
        return (c_s - self.damping(actions)) * (x[:, 4 + IS] - x[:, 4 + IU])

    def damping(self, actions):
        """Semi-active damper coefficient(s) [N s/m] of action(s) (floats or arrays) in ``[-1, 1]``:
        ``c_min + (a + 1) / 2 (c_max - c_min)``."""
        return self.c_min + (actions + 1.0) * (0.5 * (self.c_max - self.c_min))

    def step_info(self, a_w, sd, dtl, force, actions) -> dict:
        """A step's info from its outputs at the step's start (floats, or ``(n,)`` arrays alike): ``a_w``
        [m/s^2], ``SD`` [m], ``DTL`` [1], ``force`` [N], the instantaneous margins ``rattle = |SD| - s_max`` [m]
        and ``road_holding = -1 - DTL`` (``<= 0``: the tyre keeps contact) and, semi-active, ``damping``."""
        info = {"a_w": a_w, "SD": sd, "DTL": dtl, "force": force, "rattle": abs(sd) - self.s_max,
                "road_holding": -1.0 - dtl}
        if self.semi_active:
            info["damping"] = self.damping(actions)
        return info

    def damping_to_action(self, c) -> np.ndarray:
        """Action(s) in ``[-1, 1]`` of semi-active damper coefficient(s) ``c`` [N s/m], clipped to the range."""
        c = np.clip(np.asarray(c, dtype=float), self.c_min, self.c_max)
        return 2.0 * (c - self.c_min) / (self.c_max - self.c_min) - 1.0

    def replace(self, **changes) -> "ControlSetup":
        """A copy with some keywords changed (validated again). The design stays the one resolved here unless
        ``design=None`` (the reference optimum at the new nominal condition) or another design is passed."""
        return dataclasses.replace(self, **changes)


__all__ = ["DEFAULT_DAMPER_RANGE", "DEFAULT_SENSOR_NOISE", "DEFAULT_U_MAX", "DiscretePlant",
           "ControlSetup", "NOISE_DROP_LIMIT", "NOISE_RTOL", "OBSERVATIONS"]
