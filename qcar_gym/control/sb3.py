"""stable-baselines3 adapter of ``qcar_gym/SeatSuspensionControl-v0``: a ``VecEnv`` over the batched vector env.

Needs the ``rl`` extra (``pip install "qcar-gym[rl]"``); importing this module without stable-baselines3 raises
:class:`~qcar_gym.utils.extras.MissingExtraError` naming it.

>>> from qcar_gym.control.sb3 import ControlVecEnv
>>> venv = ControlVecEnv(4, T=3)
>>> venv.seed(0)
[0, 1, 2, 3]
>>> obs = venv.reset()
>>> obs.shape
(4, 16)
>>> for _ in range(3):
...     obs, rewards, dones, infos = venv.step(venv.action_space.sample()[None].repeat(4, axis=0))
>>> dones.tolist(), sorted(infos[0])
([True, True, True, True], ['TimeLimit.truncated', 'terminal_observation'])
"""

from __future__ import annotations

import numpy as np

from qcar_gym.utils.extras import require

require("stable_baselines3.common.vec_env", "qcar_gym.control.sb3 (the stable-baselines3 adapter of the control env)")

from qcar_gym.envs.control import SeatSuspensionControlVectorEnv  # noqa: E402
from qcar_gym.envs.sb3 import SharedEvaluatorVecEnv  # noqa: E402


class ControlVecEnv(SharedEvaluatorVecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` control episodes stepped in one batched call.

    Parameters
    ----------
    num_envs : int
        Number of parallel episodes (>= 1).
    **env_kwargs
        Keywords of the env (:class:`~qcar_gym.control.setup.ControlSetup`).

    Notes
    -----
    It runs :class:`~qcar_gym.envs.control.SeatSuspensionControlVectorEnv` with ``autoreset_mode="SameStep"``:
    an episode that ends (truncated after ``T`` steps) is reset in the same step, its last observation in
    ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"] = True``, as SB3 expects; the
    other infos are empty (the vector env's ``env.envs`` has the physical ones). ``seed(s)`` before ``reset()``
    seeds the vector env's one generator with ``s``. Rewards are float32.
    """

    def __init__(self, num_envs: int, **env_kwargs):
        self.envs = SeatSuspensionControlVectorEnv(num_envs, autoreset_mode="SameStep", **env_kwargs)
        self.setup = self.envs.setup
        super().__init__(self.envs.num_envs, self.envs.single_observation_space, self.envs.single_action_space)
        self._actions: np.ndarray | None = None
        self.closed = False

    def reset(self) -> np.ndarray:
        """Observations ``(num_envs, d)`` of new episodes (seeded by :meth:`seed` if it was called)."""
        seed = self._seeds[0]
        obs, _ = self.envs.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_wait() called without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, infos = self.envs.step(np.asarray(actions).reshape(self.num_envs, 1))
        dones = terminated | truncated
        out = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            out[i] = {"terminal_observation": infos["final_obs"][i],
                      "TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
        return obs, rewards.astype(np.float32), dones, out


__all__ = ["ControlVecEnv"]
