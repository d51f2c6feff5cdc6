"""``qcar_gym/SeatSuspensionContext-v0``: design for the condition each episode draws, and its batched vector env."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode

from qcar_gym.envs.context_task import ContextTask, context_info_row
from qcar_gym.envs.spaces import action_space
from qcar_gym.envs.vector_autoreset import BatchedOneStepVectorEnv, check_num_envs, parse_autoreset_mode, scatter_info


class SeatSuspensionContextEnv(gym.Env[np.ndarray, np.ndarray]):
    """Contextual one-step design: observe a condition (driver, road, speed), propose a design for it.

    Each episode draws an operating condition -- the driver mass ``m`` [kg] and, on the ride problem, the
    driving ``speed`` [m/s] and ISO 8608 ``road_class`` -- and the agent proposes one seat/suspension design for
    it. A policy trained here maps a condition straight to a design (amortised design).

    ## Action Space
    ``Box(-1, 1, (4,), float32)`` mapped affinely onto the design box, exactly as ``SeatSuspension-v0``
    (:func:`qcar_gym.envs.spaces.action_to_design`).

    ## Observation Space
    ``Box(0, 1, (k,), float32)``: the normalised condition (:meth:`qcar_gym.problems.conditions.ConditionSpace.normalise`):
    ``(m - 50) / 60`` for the paper problem; ``((m - 50) / 60, (speed - 10) / 25, class index / 4)`` (A = 0 ...
    E = 1) for the ride problem.

    ## Rewards
    As ``SeatSuspension-v0`` at the episode's condition: ``-f(x)`` on the paper problem (``J_mixed`` normalised by
    the ideal point OF THAT CONDITION), ``-(f(x) + penalty * v(x))`` on the ride problem with ``v`` the total
    constraint violation (rattle [m] + road holding [1]) and ``penalty`` the ride default unless given
    (:meth:`~qcar_gym.envs.context_task.ContextTask.default_penalty`: the project's one exact-penalty rule,
    :mod:`qcar_gym.problems.penalty`, pooled over the shipped dataset's conditions; computed from the dataset's rows
    on first use when its card predates the rule).

    ## Starting State
    ``reset`` draws the condition from ``self.np_random`` (uniform over the problem's ranges, or over
    ``condition_distribution``) unless ``options={"conditions": {...}}`` gives it (any subset of the condition
    names; the others take the base problem's values, e.g. ``road_class="C"``, ``speed=25``, ``m=65``).

    ## Episode End
    One step: ``terminated=True``, ``truncated=False``; stepping again before ``reset`` raises ``ResetNeeded``.

    ## Info
    ``reset``: ``{"conditions": {name: value}}``. ``step``: ``"x"`` the design, every metric, the condition, on
    the ride problem every constraint value, ``"violation"`` and ``"feasible"``; with ``regret_info=True`` also
    ``"optimum"`` ``f*(condition)`` and ``"regret" = f - f*(condition)`` where ``f`` is what the reward is minus
    (so ``regret >= 0`` up to the reference solver's 1e-6 accuracy, 0 at the reference design; ``nan`` where the
    condition has no feasible design). ``f*`` comes from the dataset shipped in the package when the condition is
    one of its grid points, else from the reference solver (memoised; longer for ``J_mixed`` of the paper problem,
    which needs the condition's ideal point).

    ## Arguments
    ``gymnasium.make("qcar_gym/SeatSuspensionContext-v0", problem="ride", objective=None,
    condition_distribution=None, regret_info=False, penalty=None, info_metrics=None, **problem_kwargs)`` -- see
    :class:`~qcar_gym.envs.context_task.ContextTask`; any registered problem with a condition space works. The
    batched vector version is :class:`SeatSuspensionContextVectorEnv`; for stable-baselines3 see
    :class:`qcar_gym.envs.sb3.ContextDesignVecEnv`.

    ## Example
    >>> import gymnasium as gym, numpy as np, qcar_gym
    >>> env = gym.make("qcar_gym/SeatSuspensionContext-v0", regret_info=True)
    >>> obs, info = env.reset(seed=0, options={"conditions": {"m": 80.0, "speed": 20.0, "road_class": "B"}})
    >>> obs
    array([0.5 , 0.4 , 0.25], dtype=float32)
    >>> _, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    >>> bool(info["feasible"]), info["regret"] > 0
    (True, True)

    ## Version History
    * v0: any registered problem with a condition space, through the Problem contract; ``info_metrics=``.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, problem: str = "ride", objective: str | None = None, *, condition_distribution=None,
                 regret_info: bool = False, penalty: float | None = None, info_metrics=None,
                 render_mode: str | None = None, **problem_kwargs):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        self.render_mode = None
        self.task = ContextTask(problem, objective, condition_distribution=condition_distribution,
                                regret_info=regret_info, penalty=penalty, info_metrics=info_metrics, **problem_kwargs)
        self.action_space = action_space(len(self.task.bounds))
        self.observation_space = self.task.observation_space
        self._condition: dict[str, Any] | None = None
        self._needs_reset = True

    @property
    def condition(self) -> dict[str, Any] | None:
        """The condition of the current (or last) episode; ``None`` before the first reset."""
        return None if self._condition is None else dict(self._condition)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        given = options.pop("conditions", None)
        if options:
            raise ValueError(f"reset options other than 'conditions' are not supported, got keys {sorted(options)}")
        self._condition = self.task.draw(self.np_random) if given is None else self.task.condition(given)
        self._needs_reset = False
        return self.task.observe([self._condition])[0], {"conditions": dict(self._condition)}

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): every episode of this env is a single step")
        out = self.task.outcome(action, [self._condition], batched=False)
        self._needs_reset = True
        obs = self.task.observe([self._condition])[0]
        return obs, float(out.rewards[0]), True, False, context_info_row(out.info, 0)


class SeatSuspensionContextVectorEnv(BatchedOneStepVectorEnv):
    """``num_envs`` copies of :class:`SeatSuspensionContextEnv` stepped in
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
        As :class:`~qcar_gym.envs.design.SeatSuspensionVectorEnv`: ``SAME_STEP`` (default; step
        infos under ``infos["final_info"]``), ``NEXT_STEP`` or ``DISABLED``.
    problem, objective, condition_distribution, regret_info, penalty, info_metrics, **problem_kwargs
        As for the single env (:class:`~qcar_gym.envs.context_task.ContextTask`).

    Notes
    -----
    ``reset(options={"conditions": {...}})`` sets the condition of every reset sub-env (a scalar per name, as a
    ``SyncVectorEnv`` passes one options dict to all) or of each (an ``(N,)`` array per name).
    """

    _extra_reset_options = ("conditions",)

    def __init__(self, num_envs: int = 1, problem: str = "ride", objective: str | None = None, *,
                 condition_distribution=None, regret_info: bool = False, penalty: float | None = None,
                 info_metrics=None, autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP, render_mode: str | None = None,
                 **problem_kwargs):
        num_envs = check_num_envs(num_envs)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.task = ContextTask(problem, objective, condition_distribution=condition_distribution,
                                regret_info=regret_info, penalty=penalty, info_metrics=info_metrics, **problem_kwargs)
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


__all__ = ["SeatSuspensionContextEnv", "SeatSuspensionContextVectorEnv"]
