"""SB3-like agents for the control track's tests, named in a config as ``"tests.support.control_agents:Class"``.

They take an SB3 algorithm's constructor keywords (``policy, env, seed, verbose, device``), ``learn`` by stepping
their env for the asked env-steps (as an agent collecting experience would; the track counts them) and
``predict`` a fixed baseline of :mod:`qcar_gym.control` on the observations: the track runs them exactly as it runs
PPO or SAC, so a run of :class:`LQRAgent` must close the passive -> LQR gap (a fraction of about 1) and one of
:class:`PassiveAgent` none of it.
"""

from __future__ import annotations

import numpy as np

from qcar_gym.control.policies import PassivePolicy, lqr_policy


class BaselineAgent:
    """An agent that plays ``make(setup)`` (a :class:`qcar_gym.control.policies.Policy`) and learns nothing."""

    make = staticmethod(PassivePolicy)

    def __init__(self, policy, env, seed=None, verbose=0, device="cpu", **options):
        if options:
            raise TypeError(f"{type(self).__name__} takes no options, got {sorted(options)}")
        self.env = env
        self.policy = self.make(env.get_attr("setup")[0])
        self.num_timesteps = 0
        self._obs = None
        if seed is not None:
            env.seed(seed)

    def learn(self, total_timesteps: int, reset_num_timesteps: bool = True, **kwargs):
        if reset_num_timesteps or self._obs is None:
            self._obs = self.env.reset()
        target = self.num_timesteps + total_timesteps if not reset_num_timesteps else total_timesteps
        self.num_timesteps = 0 if reset_num_timesteps else self.num_timesteps
        while self.num_timesteps < target:
            self._obs, _, _, _ = self.env.step(self.policy(self._obs).astype(np.float32))
            self.num_timesteps += self.env.num_envs
        return self

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return self.policy(np.asarray(observation)).astype(np.float32), state


class PassiveAgent(BaselineAgent):
    """The passive car (no force; semi-active: the damper held at the design's ``c_s``)."""


class LQRAgent(BaselineAgent):
    """The stationary LQR of the task's nominal plant, clipped at ``u_max`` (active actuators, state observation)."""

    make = staticmethod(lqr_policy)


class FailingAgent(BaselineAgent):
    """An agent whose training raises (a failing run: recorded, the sweep goes on)."""

    def learn(self, total_timesteps: int, reset_num_timesteps: bool = True, **kwargs):
        raise RuntimeError("this agent fails on purpose")


class OvershootingAgent(BaselineAgent):
    """An agent that takes one env-step more than asked (its checkpoints miss: the run fails, naming why)."""

    def learn(self, total_timesteps: int, reset_num_timesteps: bool = True, **kwargs):
        return super().learn(total_timesteps + 1, reset_num_timesteps, **kwargs)
