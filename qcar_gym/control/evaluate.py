"""Expected episode returns of the baselines: exact where the closed loop is linear, Monte Carlo otherwise.

:func:`exact_return` gives ``-E[sum_k l(x_k, u_k)]`` over an episode from the passive stationary start for the
policies whose closed loop is a linear system (passive, unclipped linear state feedback, LQG, finite-horizon
LQR: covariance recursions of :mod:`qcar_gym.control.riccati`); a clipping policy's exact value is that of its
unclipped law, so it holds while ``saturation_fraction`` is 0. :func:`monte_carlo_return` runs one episode per
sub-env of the vector env and gives the mean return with its standard error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.control.policies import FiniteHorizonPolicy, LQGPolicy, Policy
from qcar_gym.control.riccati import finite_horizon_lqr, linear_feedback_cost, lq_model, lqg_cost


@dataclass(frozen=True)
class MonteCarloResult:
    """Episode returns ``(n,)`` of one batch, their mean, its standard error ``std / sqrt(n)`` and the policy's
    saturation fraction over the batch."""

    returns: np.ndarray
    mean: float
    se: float
    saturation_fraction: float


def monte_carlo_return(envs, policy: Policy, *, seed: int) -> MonteCarloResult:
    """One episode per sub-env of ``envs`` (a :class:`~qcar_gym.envs.control.SeatSuspensionControlVectorEnv`,
    reset with ``seed``) under ``policy``: ``T`` steps, every sub-env truncated together at the end."""
    obs, _ = envs.reset(seed=seed)
    n = envs.num_envs
    policy.reset(n)
    total = np.zeros(n)
    truncated = np.zeros(n, dtype=bool)
    for _ in range(envs.setup.T):
        obs, reward, terminated, truncated, _ = envs.step(policy(obs))
        total += reward
    if not truncated.all() or terminated.any():
        raise ValueError("every episode must end by truncation after T steps")
    se = float(total.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return MonteCarloResult(returns=total, mean=float(total.mean()), se=se,
                            saturation_fraction=policy.saturation_fraction)


def exact_return(policy: Policy) -> float | None:
    """Exact expected episode return of ``policy`` on its setup's nominal plant (``T`` steps, ``x_0`` from the
    passive stationary law), or ``None`` where its closed loop is not linear (semi-active laws). Clipping
    policies get their unclipped law's value."""
    setup = policy.setup
    lq = lq_model(setup.nominal_plant, setup.sensor_noise)
    if isinstance(policy, LQGPolicy):
        return -lqg_cost(lq, policy.K, policy.gains, setup.T)
    if isinstance(policy, FiniteHorizonPolicy):
        return -finite_horizon_lqr(lq, setup.T).expected_cost
    if policy.linear_gain is not None:
        return -linear_feedback_cost(lq, policy.linear_gain, setup.T)
    return None


def stationary_cost(policy: Policy) -> float | None:
    """Exact average cost per step in the stationary state of a linear policy's unclipped law (Lyapunov), or
    ``None`` (semi-active laws; time-varying policies)."""
    setup = policy.setup
    if policy.linear_gain is None:
        return None
    return linear_feedback_cost(lq_model(setup.nominal_plant, setup.sensor_noise), policy.linear_gain)


__all__ = ["MonteCarloResult", "exact_return", "monte_carlo_return", "stationary_cost"]
