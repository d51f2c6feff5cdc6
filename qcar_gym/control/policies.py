"""Baseline controllers of the control task as batched policies ``policy(obs) -> actions``.

Every policy maps observations ``(n, d)`` of the env built with ``setup`` (at its nominal condition) to actions
``(n, 1)`` in ``[-1, 1]`` (float64), has ``reset(n)`` (called before an episode batch; it clears any filter
state) and ``saturation_fraction`` (the fraction of its decisions since then where the force it wanted was not
available: clipped at ``u_max``, or outside the damper's range). ``linear_gain`` is ``K`` when the policy is the
linear law ``u = -K x`` (its exact cost is :func:`qcar_gym.control.riccati.linear_feedback_cost` as long as it
does not saturate), else ``None``.

* :class:`PassivePolicy` -- no force (semi-active: ``c = c_s``).
* :class:`StateFeedbackPolicy` -- ``u = clip(-K x, -u_max, u_max)`` on the ``"state"`` observation: the LQR
  (:func:`lqr_policy`), active skyhook ``u = -c_sky z_s'`` and groundhook ``u = c_gnd z_u'``
  (:func:`skyhook_policy`, :func:`groundhook_policy`; in parallel with the passive ``c_s``).
* :class:`SemiActivePolicy` -- a desired damper force ``f = -K_f x`` realised as well as the damper can:
  ``c = clip(-f / (z_s' - z_u'), c_min, c_max)``: skyhook ``f = -c_sky z_s'``, groundhook ``f = c_gnd z_u'``
  and the clipped-optimal LQR ``f = -K x - c_s (z_s' - z_u')`` (:func:`clipped_optimal_policy`).
* :class:`LQGPolicy` -- ``u = clip(-K x_hat)`` on the ``"sensors"`` observation with the episode's
  time-varying Kalman filter (:func:`qcar_gym.control.riccati.kalman_gains`).
* :class:`FiniteHorizonPolicy` -- the finite-horizon optimal time-varying gains (counts its steps).
"""

from __future__ import annotations

import numpy as np

from qcar_gym.control.plant import N_AUG, V_REL_ROW
from qcar_gym.control.riccati import finite_horizon_lqr, kalman_gains, lq_model, lqr
from qcar_gym.control.setup import ControlSetup
from qcar_gym.model.state_space import IS, IU

#: Default skyhook and groundhook damping [N s/m] (not tuned; docs/control.md shows the active skyhook's exact
#: stationary cost over a grid of gains).
DEFAULT_SKYHOOK = 1_000.0
DEFAULT_GROUNDHOOK = 1_000.0


class Policy:
    """Base of the baselines: ``reset``, saturation bookkeeping; subclasses implement ``__call__``."""

    name = "policy"
    linear_gain: np.ndarray | None = None

    def __init__(self, setup: ControlSetup):
        self.setup = setup
        self._decisions = 0
        self._saturated = 0

    def reset(self, n: int) -> None:
        """Start ``n`` new episodes: clear the saturation count (and a filter's or counter's state)."""
        self._decisions = 0
        self._saturated = 0

    @property
    def saturation_fraction(self) -> float:
        """Fraction of the decisions since :meth:`reset` whose wanted force was not available (0 before any)."""
        return self._saturated / self._decisions if self._decisions else 0.0

    def _count(self, saturated: np.ndarray) -> None:
        self._decisions += saturated.size
        self._saturated += int(np.count_nonzero(saturated))

    def _state(self, obs) -> np.ndarray:
        if self.setup.observation != "state":
            raise ValueError(f"{self.name} needs the 'state' observation, the setup has {self.setup.observation!r}")
        return np.asarray(obs, dtype=float)[:, :N_AUG] * self.setup.state_scale

    def _force_action(self, u: np.ndarray) -> np.ndarray:
        """Actions ``(n, 1)`` of wanted active forces ``u`` (n,), clipped at ``u_max`` (counted)."""
        a = u / self.setup.u_max
        self._count(np.abs(a) > 1.0)
        return np.clip(a, -1.0, 1.0)[:, None]


class PassivePolicy(Policy):
    """The passive car: zero force, or the damper held at the design's ``c_s`` (semi-active)."""

    name = "passive"

    def __init__(self, setup: ControlSetup):
        super().__init__(setup)
        self.linear_gain = np.zeros(N_AUG)
        self._action = float(setup.damping_to_action(setup.design[3])) if setup.semi_active else 0.0

    def __call__(self, obs) -> np.ndarray:
        n = np.shape(obs)[0]
        self._count(np.zeros(n, dtype=bool))
        return np.full((n, 1), self._action)


class StateFeedbackPolicy(Policy):
    """``u = clip(-K x, -u_max, u_max)`` for an active actuator, ``x`` from the ``"state"`` observation."""

    def __init__(self, setup: ControlSetup, K, name: str):
        super().__init__(setup)
        if setup.semi_active:
            raise ValueError("a state-feedback force needs an active actuator ('suspension' or 'seat'); for the "
                             "semi-active damper use SemiActivePolicy")
        self.linear_gain = np.asarray(K, dtype=float)
        self.name = name

    def __call__(self, obs) -> np.ndarray:
        return self._force_action(-(self._state(obs) @ self.linear_gain))


class SemiActivePolicy(Policy):
    """Damper coefficient realising the desired damper force ``f = -K_f x`` as well as ``[c_min, c_max]``
    allows: ``c = clip(-f / v, c_min, c_max)``, ``v = z_s' - z_u'`` (``c = c_s`` where ``v = 0``)."""

    def __init__(self, setup: ControlSetup, K_f, name: str):
        super().__init__(setup)
        if not setup.semi_active:
            raise ValueError(f"SemiActivePolicy needs the 'semi-active' actuator, the setup has {setup.actuator!r}")
        self.K_f = np.asarray(K_f, dtype=float)
        self.name = name

    def __call__(self, obs) -> np.ndarray:
        x = self._state(obs)
        f = -(x @ self.K_f)
        v = x @ V_REL_ROW
        moving = v != 0.0
        c = np.full(len(x), self.setup.design[3])
        c[moving] = -f[moving] / v[moving]
        s = self.setup
        self._count(moving & ((c < s.c_min) | (c > s.c_max)))
        return s.damping_to_action(c)[:, None]


def _gain(index: int, value: float) -> np.ndarray:
    K = np.zeros(N_AUG)
    K[index] = value
    return K


def lqr_policy(setup: ControlSetup) -> StateFeedbackPolicy:
    """The stationary LQR of the nominal plant, clipped at ``u_max``."""
    return StateFeedbackPolicy(setup, lqr(lq_model(setup.nominal_plant, setup.sensor_noise)).K, "LQR")


def skyhook_policy(setup: ControlSetup, c_sky: float = DEFAULT_SKYHOOK) -> Policy:
    """Skyhook: active ``u = -c_sky z_s'`` (with the passive ``c_s``), or the semi-active damper tracking the
    force ``-c_sky z_s'``."""
    K = _gain(4 + IS, c_sky)
    return SemiActivePolicy(setup, K, "skyhook") if setup.semi_active else StateFeedbackPolicy(setup, K, "skyhook")


def groundhook_policy(setup: ControlSetup, c_gnd: float = DEFAULT_GROUNDHOOK) -> Policy:
    """Groundhook: active ``u = c_gnd z_u'`` (the wheel feels ``-c_gnd z_u'``), or the semi-active damper tracking
    that force."""
    K = _gain(4 + IU, -c_gnd)
    return (SemiActivePolicy(setup, K, "groundhook") if setup.semi_active
            else StateFeedbackPolicy(setup, K, "groundhook"))


def clipped_optimal_policy(setup: ControlSetup) -> SemiActivePolicy:
    """Clipped-optimal semi-active control: the damper tracks the total force of the suspension LQR
    (``-K x`` beyond the passive ``-c_s v``) as well as its range allows."""
    K = lqr(lq_model(setup.nominal_plant, setup.sensor_noise)).K
    return SemiActivePolicy(setup, K + setup.design[3] * V_REL_ROW, "clipped-optimal")


class LQGPolicy(Policy):
    """``u_k = clip(-K x_hat_k)`` with the Kalman estimate after the ``"sensors"`` observation ``y_k``.

    The filter is the episode's time-varying one from the prior ``N(0, P0)`` (its gains for the ``T`` steps,
    the last one after); ``x_hat`` propagates with the force actually applied. Active actuators only.
    """

    name = "LQG"

    def __init__(self, setup: ControlSetup, K=None):
        super().__init__(setup)
        if setup.semi_active or setup.observation != "sensors":
            raise ValueError("LQGPolicy needs an active actuator and the 'sensors' observation, got "
                             f"actuator={setup.actuator!r}, observation={setup.observation!r}")
        lq = lq_model(setup.nominal_plant, setup.sensor_noise)
        self.lq = lq
        self.K = lqr(lq).K if K is None else np.asarray(K, dtype=float)
        self.gains = kalman_gains(lq, setup.T).L  # (T, N, 4)
        self._scale = setup.sensor_scale
        self.reset(1)

    def reset(self, n: int) -> None:
        super().reset(n)
        self._prior = np.zeros((n, N_AUG))
        self._u = np.zeros(n)
        self._k = 0

    def __call__(self, obs) -> np.ndarray:
        y = np.asarray(obs, dtype=float)[:, :4] * self._scale - self._u[:, None] * self.lq.D
        L = self.gains[min(self._k, len(self.gains) - 1)]
        x_hat = self._prior + (y - self._prior @ self.lq.C.T) @ L.T
        a = self._force_action(-(x_hat @ self.K))
        self._u = a[:, 0] * self.setup.u_max
        self._prior = x_hat @ self.lq.Phi.T + self._u[:, None] * self.lq.Gamma
        self._k += 1
        return a


class FiniteHorizonPolicy(Policy):
    """The finite-horizon optimal state feedback ``u_k = clip(-K_k x_k)`` of the ``T``-step episode
    (:func:`qcar_gym.control.riccati.finite_horizon_lqr`); counts its calls since :meth:`reset`."""

    name = "finite-horizon LQR"

    def __init__(self, setup: ControlSetup):
        super().__init__(setup)
        if setup.semi_active:
            raise ValueError("FiniteHorizonPolicy needs an active actuator ('suspension' or 'seat')")
        self.gains = finite_horizon_lqr(lq_model(setup.nominal_plant, setup.sensor_noise), setup.T).gains
        self._k = 0

    def reset(self, n: int) -> None:
        super().reset(n)
        self._k = 0

    def __call__(self, obs) -> np.ndarray:
        if self._k >= len(self.gains):
            raise ValueError(f"{self.name} has gains for {len(self.gains)} steps; reset() before a new episode")
        K = self.gains[self._k]
        self._k += 1
        return self._force_action(-(self._state(obs) @ K))


def baselines(setup: ControlSetup) -> list[Policy]:
    """The baselines of ``setup``'s actuator and observation: passive and, per actuator, ``"state"``: LQR,
    skyhook, groundhook (suspension); LQR (seat); skyhook, groundhook, clipped-optimal (semi-active);
    ``"sensors"``: LQG (active actuators)."""
    out: list[Policy] = [PassivePolicy(setup)]
    if setup.observation == "sensors":
        return out + ([] if setup.semi_active else [LQGPolicy(setup)])
    if setup.semi_active:
        return out + [skyhook_policy(setup), groundhook_policy(setup), clipped_optimal_policy(setup)]
    out.append(lqr_policy(setup))
    if setup.actuator == "suspension":
        out += [skyhook_policy(setup), groundhook_policy(setup)]
    return out


__all__ = ["DEFAULT_GROUNDHOOK", "DEFAULT_SKYHOOK", "FiniteHorizonPolicy", "LQGPolicy", "PassivePolicy", "Policy",
           "SemiActivePolicy", "StateFeedbackPolicy", "baselines", "clipped_optimal_policy", "groundhook_policy",
           "lqr_policy", "skyhook_policy"]
