"""Active and semi-active control of the quarter car with seated driver on a random road.

The physics and references behind ``qcar_gym/SeatSuspensionControl-v0`` (:mod:`qcar_gym.envs.control`) and the
co-design problem (:mod:`qcar_gym.problems.codesign`), as batched numpy functions they share (a layer above the
problems: its defaults are the ride problem's):

* :mod:`~qcar_gym.control.plant` -- the continuous road-relative model with the seat Wk filter and a force input;
  exact sampling helpers (zero-order hold, Van Loan noise, stationary covariance).
* :mod:`~qcar_gym.control.setup` -- :class:`ControlSetup` (every keyword of the env, validated) and its
  :class:`DiscretePlant` s (one row per design and condition).
* :mod:`~qcar_gym.control.riccati` -- LQR, finite-horizon LQR, Kalman filter, LQG, Lyapunov costs.
* :mod:`~qcar_gym.control.policies` -- the baselines as batched policies.
* :mod:`~qcar_gym.control.evaluate` -- exact and Monte Carlo expected returns.

The batched simulation core of the envs is :mod:`qcar_gym.envs.control_core`, their stable-baselines3 ``VecEnv``
:class:`qcar_gym.envs.sb3.ControlVecEnv`, and :mod:`qcar_gym.reports.control_table` prints the table of the
control docs page.
"""

from qcar_gym.control.evaluate import MonteCarloResult, exact_return, monte_carlo_return, stationary_cost
from qcar_gym.control.plant import ACTUATORS, OUTPUT_NAMES, SENSOR_NAMES, STATE_NAMES, continuous_model
from qcar_gym.control.policies import (FiniteHorizonPolicy, LQGPolicy, PassivePolicy, Policy, SemiActivePolicy,
                                       StateFeedbackPolicy, baselines, clipped_optimal_policy, groundhook_policy,
                                       lqr_policy, skyhook_policy)
from qcar_gym.control.riccati import (LQModel, closed_loop_cost, finite_horizon_lqg, finite_horizon_lqr,
                                      kalman_filter, kalman_gains, linear_feedback_cost, lq_model, lqg, lqg_cost, lqr)
from qcar_gym.control.setup import OBSERVATIONS, ControlSetup, DiscretePlant

__all__ = ["ACTUATORS", "ControlSetup", "DiscretePlant", "FiniteHorizonPolicy", "LQGPolicy",
           "LQModel", "MonteCarloResult", "OBSERVATIONS", "OUTPUT_NAMES", "PassivePolicy", "Policy", "SENSOR_NAMES",
           "STATE_NAMES", "SemiActivePolicy", "StateFeedbackPolicy", "baselines",
           "clipped_optimal_policy", "closed_loop_cost", "continuous_model", "exact_return", "finite_horizon_lqg",
           "finite_horizon_lqr", "groundhook_policy", "kalman_filter", "kalman_gains", "linear_feedback_cost",
           "lq_model", "lqg", "lqg_cost", "lqr", "lqr_policy", "monte_carlo_return", "skyhook_policy",
           "stationary_cost"]
