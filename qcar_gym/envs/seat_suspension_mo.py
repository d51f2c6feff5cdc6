"""``qcar_gym/SeatSuspensionMO-v0``: the one-step design episode with a vector reward (MO-Gymnasium convention)."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from qcar_gym.metrics.definitions import METRICS, MIXED_TERMS
from qcar_gym.envs.context import context_space
from qcar_gym.envs.design_task import DesignTask
from qcar_gym.envs.spaces import action_space, action_to_design


class SeatSuspensionMOEnv(gym.Env[np.ndarray, np.ndarray]):
    """Multi-objective version of ``qcar_gym/SeatSuspension-v0``: reward = ``-F(x)``, one entry per objective.

    Follows MO-Gymnasium's convention: the env has a ``reward_space`` (a ``Box``) and ``step`` returns the reward
    as a vector of that space, so MO-Gymnasium's wrappers (``LinearReward``, ``MORecordEpisodeStatistics``) and
    agents work on it; ``mo_gymnasium.make("qcar_gym/SeatSuspensionMO-v0")`` creates it.

    ## Action Space / Observation Space / Episode End
    As in ``qcar_gym/SeatSuspension-v0``: ``Box(-1, 1, (4,), float32)`` mapped affinely onto the design box
    (out-of-range actions raise ``ValueError``), the 12-entry context observation, one step per episode
    (``terminated=True``).

    ## Rewards
    ``reward = -F(x)`` (float64, shape ``(k,)``) with ``F = prob.objectives(objectives)``; default
    ``objectives=("HA", "CF", "SD", "TD")``, the four objectives of the paper's global criterion.
    ``reward_space = Box(-inf, 0, (k,), float64)`` (every metric is non-negative). The metrics are in their own
    units (HA ~ 0.04-0.2, SD ~ 1e-5): scale them in the agent (e.g. by the ideal point ``info``'s reference
    optima) if it needs commensurate rewards.

    ## Info
    ``step``: ``"x"`` the physical design ``(4,)`` and every metric ``"HA", "CF", "SD", "TD", "SMA", "VDV"``
    (float); ``"road_seed"`` on a random road.

    ## Arguments
    ``gymnasium.make("qcar_gym/SeatSuspensionMO-v0", objectives=("HA", "CF", "SD", "TD"), road="step",
    road_kwargs=None, preset="paper", **overrides)``; the objectives are distinct names of
    ``("HA", "CF", "SD", "TD", "SMA", "VDV")`` (others raise ``ValueError``).

    ## Version History
    * v0: initial version.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, objectives=MIXED_TERMS, *, road="step", road_kwargs: dict | None = None,
                 preset: str = "paper", render_mode: str | None = None, **overrides):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        names = (objectives,) if isinstance(objectives, str) else tuple(objectives)
        bad = [n for n in names if n not in METRICS]
        if not names or bad or len(set(names)) != len(names):
            raise ValueError(f"objectives={objectives!r}; allowed: distinct names of {list(METRICS)}")
        self.objective_names = names
        self.render_mode = None
        # the single-objective task gives the validated configuration, the context and each episode's problem
        self.task = DesignTask(names[0], road=road, road_kwargs=road_kwargs, mixed_info=False, preset=preset,
                               **overrides)
        self.action_space = action_space(len(self.task.bounds))
        self.observation_space = context_space()
        self.reward_space = gym.spaces.Box(-np.inf, 0.0, shape=(len(names),), dtype=np.float64)
        self.reward_dim = len(names)
        self._road_seed: int | None = None
        self._problem = None if self.task.draws_road else self.task.problem_for(None)
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._road_seed, self._problem, obs, info = self.task.start_episode(self.np_random, options)
        self._needs_reset = False
        return obs, info

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): every episode of this env is a single step")
        x = action_to_design(action, self._problem.bounds, batched=False).reshape(1, -1)
        m = self._problem.metrics(x)
        reward = -np.array([m[n][0] for n in self.objective_names], dtype=np.float64)
        info = {"x": x[0].copy(), **{k: float(m[k][0]) for k in METRICS}, **self.task.reset_info(self._road_seed)}
        self._needs_reset = True
        return self.task.observation.copy(), reward, True, False, info


__all__ = ["SeatSuspensionMOEnv"]
