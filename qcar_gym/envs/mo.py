"""``qcar_gym/SeatSuspensionMO-v0``: the one-step design episode with a vector reward (MO-Gymnasium convention)."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from qcar_gym.envs.design import observation_space
from qcar_gym.envs.spaces import action_space
from qcar_gym.envs.task import DesignTask, info_row


class SeatSuspensionMOEnv(gym.Env[np.ndarray, np.ndarray]):
    """Multi-objective version of ``qcar_gym/SeatSuspension-v0``: reward = ``-F(x)``, one entry per objective.

    Follows MO-Gymnasium's convention: the env has a ``reward_space`` (a ``Box``) and ``step`` returns the reward
    as a vector of that space, so MO-Gymnasium's wrappers (``LinearReward``, ``MORecordEpisodeStatistics``) and
    agents work on it; ``mo_gymnasium.make("qcar_gym/SeatSuspensionMO-v0")`` creates it.

    ## Action Space / Observation Space / Episode End
    As in ``qcar_gym/SeatSuspension-v0``: ``Box(-1, 1, (d,), float32)`` mapped affinely onto the design box
    (out-of-range actions raise ``ValueError``), the problem's observation, one step per episode
    (``terminated=True``).

    ## Rewards
    ``reward = -F(x)`` (float64, shape ``(k,)``): the named metrics of the design, default the problem's
    ``mo_objectives`` (the paper problem's: ``("HA", "CF", "SD", "TD")``, the four terms of its global criterion).
    ``reward_space = Box(-inf, inf, (k,), float64)``. The metrics are in their own units (HA ~ 0.04-0.2, SD ~ 1e-5):
    scale them in the agent if it needs commensurate rewards. A constrained problem's constraints are not in the
    reward: the info reports them (``"violation"``, ``"feasible"``).

    ## Info
    ``step``: ``"x"`` the physical design ``(d,)``, every metric the design env reports, on a constrained problem
    each constraint value, ``"violation"`` and ``"feasible"``, and the instance info (``"road_seed"`` on a random
    road).

    ## Arguments
    ``gymnasium.make("qcar_gym/SeatSuspensionMO-v0", objectives=None, problem="paper", **problem_kwargs)``; the
    objectives are distinct metric names of the problem (others raise ``ValueError``).

    ## Version History
    * v0: any registered problem through the Problem contract (``problem=``, its keywords).
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, objectives=None, *, problem: str = "paper", render_mode: str | None = None, **problem_kwargs):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        # the single-objective task gives the validated configuration, the observation and each episode's problem
        self.task = DesignTask(problem=problem, **problem_kwargs)
        base = self.task.base
        names = base.mo_objectives if objectives is None else (
            (objectives,) if isinstance(objectives, str) else tuple(objectives))
        if not names or len(set(names)) != len(names) or not set(names) <= set(base.metric_names):
            raise ValueError(f"objectives={objectives!r}; allowed: distinct metric names of {list(base.metric_names)}"
                             + (f" (constraints {list(base.constraint_names)} are not objectives)"
                                if set(names) & set(base.constraint_names) else ""))
        self.objective_names = names
        self.render_mode = None
        self.action_space = action_space(len(self.task.bounds))
        self.observation_space = observation_space(self.task)
        self.reward_space = gym.spaces.Box(-np.inf, np.inf, shape=(len(names),), dtype=np.float64)
        self.reward_dim = len(names)
        self._problem = None if self.task.draws_instances else base
        self._instance_info: dict = {}
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._problem, obs, self._instance_info = self.task.start_episode(self.np_random, options)
        self._needs_reset = False
        return obs, dict(self._instance_info)

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): every episode of this env is a single step")
        out = self.task.outcome(self._problem, action, self._instance_info, batched=False)
        m = self._problem.values(out.info["x"], None, self.objective_names)
        reward = -np.array([m[n][0] for n in self.objective_names], dtype=np.float64)
        self._needs_reset = True
        return self.task.observation.copy(), reward, True, False, info_row(out.info, 0)


__all__ = ["SeatSuspensionMOEnv"]
