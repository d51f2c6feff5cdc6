"""Batched vector version of ``qcar_gym/SeatSuspensionContext-v0`` (its Gymnasium ``vector_entry_point``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from qcar_gym.envs.context_task import ContextTask
from qcar_gym.envs.spaces import action_space
from qcar_gym.envs.vector_autoreset import BatchedOneStepVectorEnv, check_num_envs, parse_autoreset_mode, scatter_info


class SeatSuspensionContextVectorEnv(BatchedOneStepVectorEnv):
    """``num_envs`` copies of :class:`~qcar_gym.envs.seat_suspension_context.SeatSuspensionContextEnv` stepped in
    ONE batched evaluation over their mixed conditions (the problem's per-row conditions).

    ``gymnasium.make_vec("qcar_gym/SeatSuspensionContext-v0", num_envs=N, vectorization_mode="vector_entry_point",
    **env_kwargs)`` builds it. Observations, rewards, terminations, truncations and infos equal those of ``N``
    single envs under :class:`gymnasium.vector.SyncVectorEnv` with the same ``autoreset_mode`` and seeds (sub-env
    ``i`` of ``reset(seed=s)`` is seeded ``s + i`` and draws its conditions from its own generator), infos in
    Gymnasium's dict-of-arrays form with ``_key`` masks (condition names as object arrays for strings).

    Parameters
    ----------
    num_envs : int
        Number of sub-environments (>= 1).
    autoreset_mode : AutoresetMode or str
        As :class:`~qcar_gym.envs.seat_suspension_vector.SeatSuspensionVectorEnv`: ``SAME_STEP`` (default; step
        infos under ``infos["final_info"]``), ``NEXT_STEP`` or ``DISABLED``.
    problem, objective, condition_distribution, regret_info, penalty, **problem_kwargs
        As for the single env (:class:`~qcar_gym.envs.context_task.ContextTask`).

    ``reset(options={"conditions": {...}})`` sets the condition of every reset sub-env (a scalar per name, as a
    ``SyncVectorEnv`` passes one options dict to all) or of each (an ``(N,)`` array per name).
    """

    _extra_reset_options = ("conditions",)

    def __init__(self, num_envs: int = 1, problem: str = "ride", objective: str | None = None, *,
                 condition_distribution=None, regret_info: bool = False, penalty: float | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP, render_mode: str | None = None,
                 **problem_kwargs):
        num_envs = check_num_envs(num_envs)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.task = ContextTask(problem, objective, condition_distribution=condition_distribution,
                                regret_info=regret_info, penalty=penalty, **problem_kwargs)
        self._init_batch(num_envs, autoreset_mode, action_space(len(self.task.bounds)), self.task.observation_space)
        self._conditions: list[dict[str, Any] | None] = [None] * self.num_envs

    @property
    def conditions(self) -> list[dict[str, Any] | None]:
        """Each sub-env's current condition."""
        return [None if c is None else dict(c) for c in self._conditions]

    def _given_from_options(self, options: dict[str, Any]) -> list[dict[str, Any]] | None:
        """Per-sub-env conditions set by ``options["conditions"]`` (``None`` when not given)."""
        given = options.get("conditions")
        if given is None:
            return None
        if not isinstance(given, dict):
            raise ValueError(f"options['conditions'] must be a dict {{name: value(s)}}, got {given!r}")
        cols = self.task.space.check(given, self.num_envs)
        return [self.task.condition(self.task.space.row(cols, i)) for i in range(self.num_envs)]

    def _reset_envs(self, idx: np.ndarray, infos: dict, given: list | None = None) -> dict:
        """Start new episodes in sub-envs ``idx`` (drawing their conditions unless given)."""
        self._ended[idx] = False
        for i in idx:
            self._conditions[i] = self.task.draw(self._rng(i)) if given is None else given[i]
        if len(idx):
            scatter_info(infos, {"conditions": _condition_columns([self._conditions[i] for i in idx])}, idx,
                         self.num_envs)
        return infos

    def _evaluate(self, actions: np.ndarray, stepping: np.ndarray, rewards: np.ndarray, infos: dict) -> None:
        """All stepping sub-envs at their own conditions in one ``task.outcome`` call."""
        out = self.task.outcome(actions[stepping], [self._conditions[i] for i in stepping])
        rewards[stepping] = out.rewards
        scatter_info(infos, out.info, stepping, self.num_envs)

    def _observations(self) -> np.ndarray:
        if any(c is None for c in self._conditions):  # a sub-env never reset (reset_mask): observe zeros
            obs = np.zeros(self.observation_space.shape, dtype=np.float32)
            done = [i for i, c in enumerate(self._conditions) if c is not None]
            if done:
                obs[done] = self.task.observe([self._conditions[i] for i in done])
            return obs
        return self.task.observe(self._conditions)


def _condition_columns(conditions: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Conditions as info columns: floats as float64, strings as object arrays (as ``SyncVectorEnv`` builds them)."""
    return {k: np.array([c[k] for c in conditions], dtype=object if isinstance(conditions[0][k], str) else np.float64)
            for k in conditions[0]}


__all__ = ["SeatSuspensionContextVectorEnv"]
