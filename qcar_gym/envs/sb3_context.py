"""stable-baselines3 adapter of the contextual design env: N one-step episodes, each at its own condition, per
``step``, evaluated in ONE batched per-row call (:class:`~qcar_gym.envs.context_task.ContextTask`).

>>> from qcar_gym.envs.sb3_context import ContextDesignVecEnv
>>> venv = ContextDesignVecEnv(num_envs=4, seed=0, penalty=250.0)
>>> venv.reset().shape
(4, 3)
>>> obs, rewards, dones, infos = venv.step(venv.action_space.sample()[None].repeat(4, axis=0))
>>> dones.tolist(), sorted(infos[0])[:3]
([True, True, True, True], ['AW_head', 'AW_seat', 'DTL'])
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qcar_gym.envs.context_task import ContextTask, context_info_row
from qcar_gym.envs.sb3 import SharedEvaluatorVecEnv
from qcar_gym.envs.spaces import action_space
from qcar_gym.envs.vector_autoreset import check_num_envs


class ContextDesignVecEnv(SharedEvaluatorVecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` contextual one-step episodes (observation: the normalised condition).

    Parameters
    ----------
    num_envs : int
        Parallel episodes per step (>= 1).
    seed : int, optional
        Sub-env ``i`` draws its conditions from ``numpy.random.default_rng(seed + i)`` (reseeded at a reset after
        :meth:`seed`, like SB3's own VecEnvs); the action sampler is seeded with ``seed``.
    problem, objective, condition_distribution, regret_info, penalty, **problem_kwargs
        As :class:`~qcar_gym.envs.context_task.ContextTask`.

    Notes
    -----
    ``step`` evaluates every action at its sub-env's condition in one call, returns ``rewards`` (float32; the
    contextual env's reward), ``dones`` all True, the NEXT episodes' observations (every episode is one step, so
    each step resets all sub-envs, drawing new conditions), and per sub-env the contextual env's step info plus
    ``"terminal_observation"`` (the finished episode's condition) and ``"TimeLimit.truncated": False``.
    """

    def __init__(self, num_envs: int = 1, problem: str = "ride", objective: str | None = None, *,
                 seed: int | None = None, condition_distribution=None, regret_info: bool = False,
                 penalty: float | None = None, **problem_kwargs):
        check_num_envs(num_envs)
        if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        self.task = ContextTask(problem, objective, condition_distribution=condition_distribution,
                                regret_info=regret_info, penalty=penalty, **problem_kwargs)
        super().__init__(int(num_envs), self.task.observation_space, action_space(len(self.task.bounds)))
        self.action_space.seed(seed)
        base = seed if seed is not None else int(np.random.SeedSequence().entropy % (2**32))
        self._rngs = [np.random.default_rng(base + i) for i in range(self.num_envs)]
        self._conditions: list[dict[str, Any]] = []
        self._actions: np.ndarray | None = None
        self.closed = False

    def _draw_all(self) -> None:
        self._conditions = [self.task.draw(rng) for rng in self._rngs]

    def reset(self) -> np.ndarray:
        """Draw a condition per sub-env; observations ``(num_envs, k)``."""
        if self._seeds[0] is not None:
            self.action_space.seed(self._seeds[0])
            self._rngs = [np.random.default_rng(s) for s in self._seeds]
        self._reset_seeds()
        self._reset_options()
        self._draw_all()
        self.reset_infos = [{"conditions": dict(c)} for c in self._conditions]
        return self.task.observe(self._conditions)

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_wait() called without step_async(actions)")
        if not self._conditions:
            raise ValueError("reset() before step()")
        actions, self._actions = np.asarray(self._actions), None
        if actions.shape != (self.num_envs, len(self.task.bounds)):
            raise ValueError(f"actions must have shape ({self.num_envs}, {len(self.task.bounds)}), got {actions.shape}")
        out = self.task.outcome(actions, self._conditions)
        terminal = self.task.observe(self._conditions)
        infos = []
        for i in range(self.num_envs):
            row = context_info_row(out.info, i)
            row["terminal_observation"] = terminal[i]
            row["TimeLimit.truncated"] = False
            infos.append(row)
        self._draw_all()
        self.reset_infos = [{"conditions": dict(c)} for c in self._conditions]
        return (self.task.observe(self._conditions), out.rewards.astype(np.float32),
                np.ones(self.num_envs, dtype=np.bool_), infos)


__all__ = ["ContextDesignVecEnv"]
