"""Batched vector version of ``qcar_gym/SeatSuspension-v0`` (its Gymnasium ``vector_entry_point``)."""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode

from qcar_gym.envs.context import context_space
from qcar_gym.envs.design_task import DesignTask
from qcar_gym.envs.spaces import action_space
from qcar_gym.envs.vector_autoreset import BatchedOneStepVectorEnv, check_num_envs, parse_autoreset_mode, scatter_info


class SeatSuspensionVectorEnv(BatchedOneStepVectorEnv):
    """``num_envs`` copies of :class:`~qcar_gym.envs.seat_suspension.SeatSuspensionEnv` stepped in ONE batched call.

    ``gymnasium.make_vec("qcar_gym/SeatSuspension-v0", num_envs=N, vectorization_mode="vector_entry_point",
    **env_kwargs)`` builds it. One ``step`` maps the ``(N, 4)`` actions onto designs and evaluates them with one
    ``prob.evaluate`` (or ``prob.metrics``) call per road -- a single call on a fixed road; on a random ISO road each
    sub-env has its own road, so the batch is split by road seed.

    Observations, rewards, terminations, truncations and infos are exactly those of ``N`` single envs under
    :class:`gymnasium.vector.SyncVectorEnv` with the same ``autoreset_mode`` and seeds (sub-env ``i`` of
    ``reset(seed=s)`` is seeded ``s + i``), infos in Gymnasium's dict-of-arrays form with ``_key`` masks.

    Parameters
    ----------
    num_envs : int
        Number of sub-environments (>= 1).
    autoreset_mode : AutoresetMode or str
        ``AutoresetMode.SAME_STEP`` (default, also in ``metadata["autoreset_mode"]``): every episode is one step,
        so each step ends all episodes and resets them in the same call -- no step is wasted; the step's infos
        are under ``infos["final_info"]`` (and the last observations under ``infos["final_obs"]``), the
        top-level infos are those of the resets. ``NEXT_STEP``: a sub-env whose episode ended is reset by the
        next ``step`` (reward 0, its action ignored), so every other step is wasted. ``DISABLED``: the caller
        resets ended sub-envs with ``reset(options={"reset_mask": mask})``; stepping one first raises
        ``ValueError``.
    objective, problem, road, road_kwargs, mixed_info, preset, penalty, **overrides
        As for the single env (:class:`~qcar_gym.envs.design_task.DesignTask`).

    Examples
    --------
    >>> import gymnasium as gym, numpy as np, qcar_gym
    >>> envs = gym.make_vec("qcar_gym/SeatSuspension-v0", num_envs=3, vectorization_mode="vector_entry_point")
    >>> envs.metadata["autoreset_mode"]
    <AutoresetMode.SAME_STEP: 'SameStep'>
    >>> obs, infos = envs.reset(seed=0)
    >>> obs.shape
    (3, 12)
    >>> _, rewards, terminated, truncated, infos = envs.step(np.zeros((3, 4), dtype=np.float32))
    >>> terminated.tolist(), infos["final_info"]["x"].shape
    ([True, True, True], (3, 4))
    """

    def __init__(self, num_envs: int = 1, objective: str | None = None, *, problem: str = "paper", road=None,
                 road_kwargs: dict | None = None, mixed_info: bool | None = None, preset: str | None = None,
                 penalty: float | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP, render_mode: str | None = None,
                 **overrides):
        num_envs = check_num_envs(num_envs)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (the vector env does not render; the single env renders "
                             f"with render_mode='rgb_array'), got {render_mode!r}")
        autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.task = DesignTask(objective, problem=problem, road=road, road_kwargs=road_kwargs,
                               mixed_info=mixed_info, preset=preset, penalty=penalty, **overrides)
        self._init_batch(num_envs, autoreset_mode, action_space(len(self.task.bounds)), context_space())
        n = self.num_envs
        self._road_seeds: list[int | None] = [None] * n  # only used on random roads (self._rngs likewise)
        self._problems = [None if self.task.draws_road else self.task.problem_for(None)] * n

    def _reset_envs(self, idx: np.ndarray, infos: dict, given=None) -> dict:
        """Start new episodes in sub-envs ``idx`` (drawing their roads); their reset infos go into ``infos``."""
        self._ended[idx] = False
        if not self.task.draws_road:
            return infos
        for i in idx:
            self._road_seeds[i] = self.task.draw_road_seed(self._rng(i))
            self._problems[i] = self.task.problem_for(self._road_seeds[i])
            scatter_info(infos, self.task.reset_info(self._road_seeds[i]), np.array([i]), self.num_envs)
        return infos

    def _evaluate(self, actions: np.ndarray, stepping: np.ndarray, rewards: np.ndarray, infos: dict) -> None:
        """One ``task.outcome`` call per road over the stepping sub-envs."""
        for idx in self._groups(stepping):
            out = self.task.outcome(self._problems[idx[0]], actions[idx], self._road_seeds[idx[0]])
            rewards[idx] = out.rewards
            scatter_info(infos, out.info, idx, self.num_envs)

    def _groups(self, idx: np.ndarray) -> list[np.ndarray]:
        """Split sub-env indices by road: one group on a fixed road, one per distinct road seed otherwise."""
        if len(idx) == 0:
            return []
        if not self.task.draws_road:
            return [idx]
        seeds = np.array([self._road_seeds[i] for i in idx], dtype=np.int64)
        return [idx[seeds == s] for s in np.unique(seeds)]

    def _observations(self) -> np.ndarray:
        return np.tile(self.task.observation, (self.num_envs, 1))


__all__ = ["SeatSuspensionVectorEnv"]
