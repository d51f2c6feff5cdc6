"""``qcar_gym/SeatSuspension-v0``: design the seat cushion and suspension in one step, and its batched vector env."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode

from qcar_gym.envs.spaces import action_space
from qcar_gym.envs.task import DesignTask, info_row
from qcar_gym.envs.vector_autoreset import BatchedOneStepVectorEnv, check_num_envs, parse_autoreset_mode, scatter_info


def observation_space(task: DesignTask) -> spaces.Box:
    """``Box(0, high, (k,), float32)`` of the task's problem
    (:meth:`~qcar_gym.problems.base.Problem.observation_high`)."""
    high = np.asarray(task.observation_high, dtype=np.float32)
    return spaces.Box(low=np.zeros_like(high), high=high, dtype=np.float32)


class SeatSuspensionEnv(gym.Env[np.ndarray, np.ndarray]):
    """Choose a design -- for the built-in problems the seat cushion ``(k_c, c_c)`` and suspension ``(k_s, c_s)`` of
    a quarter car with seated driver -- in one step, rewarded with minus its objective.

    Each episode is one design decision on a registered problem (:func:`qcar_gym.make_problem`): the agent observes
    the problem's (fixed) context, proposes a design, and is rewarded with minus the objective of that design plus
    the penalised constraint violation. Every problem reaches the env through the Problem contract, so a problem of
    your own (:func:`qcar_gym.register_problem`) works as the built-in ones do.

    ## Action Space
    ``Box(-1, 1, (d,), float32)``, mapped affinely onto the problem's design box in float64:
    ``x = lo + (a + 1) / 2 * (hi - lo)`` (:func:`qcar_gym.envs.spaces.action_to_design`). Paper box: ``k_c``
    2 500-20 000 N/m, ``c_c`` 131.59-1 649.3 N s/m, ``k_s`` 8 000-24 000 N/m, ``c_s`` 490-1 470 N s/m. A component
    outside ``[-1, 1]`` by more than one float32 ulp, a non-finite component or a wrong shape raises ``ValueError``
    (clip before stepping); within that rounding the design is pinned onto the box edge.

    ## Observation Space
    ``Box(0, high, (k,), float32)``: the problem's :meth:`~qcar_gym.problems.base.Problem.observation`. For the
    quarter-car problems, ``k = 12``: the normalised context (driver, vehicle, road; the table of
    :mod:`qcar_gym.problems.quarter_car`) -- ``m/65, m_s/240, m_u/36, k_y/160000, c_t/1360, k_t/45005.3``, a
    one-hot road type (step, bump, ISO 8608), the road level, speed and length (``high`` 1 for the flags, the
    largest float32 for the ratios). The ride problem reads as an ISO 8608 road of its class and speed; the robust
    problem as its base at the mass distribution's mean. It is the same for every episode of one env.

    ## Rewards
    ``reward = -(f(x) + penalty * v(x))`` for the design ``x`` of the action: ``f`` the chosen objective and
    ``v = sum_j max(g_j, 0)`` the total constraint violation (``0`` for a box-bounded problem such as the paper's).
    The default ``penalty`` of a constrained problem is its ``default_penalty(objective)``, the project's one
    exact-penalty rule (:mod:`qcar_gym.problems.penalty`: no infeasible design scores better than the constrained
    optimum, so the best reward is ``-f*``). On the paper problem the default objective is ``"mixed"``,
    ``J_mixed = sum_i ((J_i - J_i*) / J_i*)^2`` over ``HA, CF, SD, TD`` with the ideal point of the episode's
    problem; the ride problem's is ``"AW_seat"``; the robust problem's its own default (``AW_seat_mean``).

    ## Starting State
    There is no dynamic state: ``reset`` returns the observation. A problem that draws a random instance per
    episode (the paper problem on ``road="iso8608"`` without a ``"seed"`` in ``road_kwargs``) draws it from
    ``self.np_random``.

    ## Episode End
    Every episode is one step: ``terminated=True``, ``truncated=False``. Stepping again before ``reset`` raises
    :class:`gymnasium.error.ResetNeeded`.

    ## Info
    ``reset``: what the episode's instance reports (``{"road_seed": int}`` on a random road), else ``{}``.
    ``step``: ``"x"`` the physical design ``(d,)`` float64, every metric of ``info_metrics`` (default: all of the
    problem's but its ``costly_metrics`` -- the paper problem reports ``J_mixed`` only when it is the objective or
    asked for) as floats, on a constrained problem each
    constraint value (``<= 0`` feasible), ``"violation"`` and ``"feasible"``, and the reset info.

    ## Rendering
    ``render_mode=None`` (default) or ``"rgb_array"`` (for problems with a sampled ``response``, such as the
    quarter-car ones): ``render()`` returns an RGB ``uint8`` array ``(320, 480, 3)`` of the last step's design --
    its response on the episode's road with the design and objective in the title.

    ## Arguments
    ``gymnasium.make("qcar_gym/SeatSuspension-v0", problem="paper", objective=None, penalty=None,
    info_metrics=None, render_mode=None, **problem_kwargs)``

    * ``problem``: a registered problem name; ``objective``: one of its objectives (default its default);
      ``penalty``: constrained problems only, finite and >= 0; ``info_metrics``: the metrics the info reports.
    * ``**problem_kwargs``: the problem's own keywords, e.g. ``road=``, ``road_kwargs=``, ``m=`` (paper);
      ``road_class=``, ``speed=``, ``s_max=`` (ride); ``base=``, ``statistic=``, ``distribution=`` (robust).
      Unknown names raise ``ValueError`` naming the allowed ones.

    The vector version (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``) is
    :class:`SeatSuspensionVectorEnv`; for stable-baselines3 see :mod:`qcar_gym.envs.sb3`.

    ## Example
    >>> import gymnasium as gym, numpy as np, qcar_gym
    >>> env = gym.make("qcar_gym/SeatSuspension-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs[:6]
    array([1., 1., 1., 1., 1., 1.], dtype=float32)
    >>> _, reward, terminated, truncated, info = env.step(np.array([-1, -1, -1, 1], dtype=np.float32))
    >>> round(float(reward), 4), terminated, truncated
    (-0.3409, True, False)
    >>> info["x"]
    array([2500.  ,  131.59, 8000.  , 1470.  ])

    ## Version History
    * v0: one design step on any registered problem through the Problem contract (``problem=``, its own keywords,
      ``info_metrics=``); the step info holds the metrics, constraint values, violation and instance info (the
      paper problem's ideal point is ``env.unwrapped.problem.ideal``).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, objective: str | None = None, *, problem: str = "paper", penalty: float | None = None,
                 info_metrics=None, render_mode: str | None = None, **problem_kwargs):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task = DesignTask(objective, problem=problem, penalty=penalty, info_metrics=info_metrics,
                               **problem_kwargs)
        if render_mode is not None and not hasattr(self.task.base.response_problem(), "response"):
            raise ValueError(f"render_mode='rgb_array' needs a problem with a sampled response(X); problem "
                             f"{problem!r} has none")
        self.render_mode = render_mode
        self._last: tuple[np.ndarray, float] | None = None  # (design, objective value) of the last step
        self.action_space = action_space(len(self.task.bounds))
        self.observation_space = observation_space(self.task)
        self._problem = None if self.task.draws_instances else self.task.base
        self._instance_info: dict = {}
        self._needs_reset = True

    @property
    def problem(self):
        """The problem of the current (or last) episode; ``None`` before the first reset of a problem that draws
        an instance per episode."""
        return self._problem

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._problem, obs, self._instance_info = self.task.start_episode(self.np_random, options)
        self._needs_reset = False
        return obs, dict(self._instance_info)

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): every episode of this env is a single step")
        out = self.task.outcome(self._problem, action, self._instance_info, batched=False)
        self._needs_reset = True
        self._last = (out.info["x"][0].copy(), -float(out.rewards[0]))
        return self.task.observation.copy(), float(out.rewards[0]), True, False, info_row(out.info, 0)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: an RGB ``uint8`` image ``(320, 480, 3)`` of the last step's design on
        the episode's road (:func:`qcar_gym.envs.render.design_frame`); before the first step a frame of the same
        size saying so. ``None`` with ``render_mode=None``."""
        if self.render_mode is None:
            return None
        from qcar_gym.envs.render import design_frame, empty_frame

        if self._last is None:
            return empty_frame()
        x, value = self._last
        return design_frame(self._problem.response_problem(), x, value, self.task.metric)


class SeatSuspensionVectorEnv(BatchedOneStepVectorEnv):
    """``num_envs`` copies of :class:`SeatSuspensionEnv` stepped in ONE batched call.

    ``gymnasium.make_vec("qcar_gym/SeatSuspension-v0", num_envs=N, vectorization_mode="vector_entry_point",
    **env_kwargs)`` builds it. One ``step`` maps the ``(N, d)`` actions onto designs and evaluates them with one
    problem call per problem instance -- a single call unless the problem draws an instance per episode (a random
    ISO road: the batch is split by instance).

    Observations, rewards, terminations, truncations and infos are exactly those of ``N`` single envs under
    :class:`gymnasium.vector.SyncVectorEnv` with the same ``autoreset_mode`` and seeds (sub-env ``i`` of
    ``reset(seed=s)`` is seeded ``s + i``), infos in Gymnasium's dict-of-arrays form with ``_key`` masks.

    Parameters
    ----------
    num_envs : int
        Number of sub-environments (>= 1).
    autoreset_mode : AutoresetMode or str
        ``AutoresetMode.SAME_STEP`` (default): every episode is one step, so each step ends all episodes and resets
        them in the same call; the step's infos are under ``infos["final_info"]`` (the last observations under
        ``infos["final_obs"]``), the top-level infos are those of the resets. ``NEXT_STEP``: an ended sub-env is
        reset by the next ``step`` (reward 0, its action ignored). ``DISABLED``: the caller resets ended sub-envs
        with ``reset(options={"reset_mask": mask})``; stepping one first raises ``ValueError``.
    objective, problem, penalty, info_metrics, **problem_kwargs
        As for the single env (:class:`~qcar_gym.envs.task.DesignTask`).

    Examples
    --------
    >>> import gymnasium as gym, numpy as np, qcar_gym
    >>> envs = gym.make_vec("qcar_gym/SeatSuspension-v0", num_envs=3, vectorization_mode="vector_entry_point")
    >>> obs, infos = envs.reset(seed=0)
    >>> obs.shape
    (3, 12)
    >>> _, rewards, terminated, truncated, infos = envs.step(np.zeros((3, 4), dtype=np.float32))
    >>> terminated.tolist(), infos["final_info"]["x"].shape
    ([True, True, True], (3, 4))
    """

    def __init__(self, num_envs: int = 1, objective: str | None = None, *, problem: str = "paper",
                 penalty: float | None = None, info_metrics=None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP, render_mode: str | None = None,
                 **problem_kwargs):
        num_envs = check_num_envs(num_envs)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (the vector env does not render; the single env renders "
                             f"with render_mode='rgb_array'), got {render_mode!r}")
        autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.task = DesignTask(objective, problem=problem, penalty=penalty, info_metrics=info_metrics,
                               **problem_kwargs)
        self._init_batch(num_envs, autoreset_mode, action_space(len(self.task.bounds)), observation_space(self.task))
        self._problems = [self.task.base] * self.num_envs
        self._infos: list[dict] = [{}] * self.num_envs

    def _reset_envs(self, idx: np.ndarray, infos: dict, given=None) -> dict:
        """Start new episodes in sub-envs ``idx`` (drawing their instances); their reset infos go into ``infos``."""
        self._ended[idx] = False
        if not self.task.draws_instances:
            return infos
        for i in idx:
            self._problems[i], _, self._infos[i] = self.task.start_episode(self._rng(i))
            scatter_info(infos, self._infos[i], np.array([i]), self.num_envs)
        return infos

    def _evaluate(self, actions: np.ndarray, stepping: np.ndarray, rewards: np.ndarray, infos: dict) -> None:
        """One ``task.outcome`` call per problem instance over the stepping sub-envs."""
        for idx in self._groups(stepping):
            out = self.task.outcome(self._problems[idx[0]], actions[idx], self._infos[idx[0]])
            rewards[idx] = out.rewards
            scatter_info(infos, out.info, idx, self.num_envs)

    def _groups(self, idx: np.ndarray) -> list[np.ndarray]:
        """Split sub-env indices by problem instance (one group unless instances are drawn per episode)."""
        if len(idx) == 0:
            return []
        if not self.task.draws_instances:
            return [idx]
        keys = np.array([self._problems[i].fingerprint() for i in idx])
        return [idx[keys == k] for k in dict.fromkeys(keys.tolist())]

    def _observations(self) -> np.ndarray:
        return np.tile(self.task.observation, (self.num_envs, 1))


__all__ = ["SeatSuspensionEnv", "SeatSuspensionVectorEnv", "observation_space"]
