"""stable-baselines3 adapters: N one-step design episodes per ``step``, evaluated in ONE batched call of the problem.

Needs the ``rl`` extra (``pip install "qcar-gym[rl]"``); importing this module without stable-baselines3
raises :class:`~qcar_gym.utils.extras.MissingExtraError` saying so.

SB3 algorithms take its own :class:`~stable_baselines3.common.vec_env.VecEnv`, not Gymnasium vector envs.
:class:`DesignVecEnv` is such a ``VecEnv`` over any batched objective ``f(X) -> (n,)`` on a box, with the
package's action map (:func:`qcar_gym.envs.spaces.action_to_design`):

>>> import qcar_gym
>>> from qcar_gym.envs.sb3 import DesignVecEnv
>>> venv = DesignVecEnv.from_problem(qcar_gym.make_problem("paper"), objective="mixed", num_envs=4)
>>> obs = venv.reset()
>>> obs.shape
(4, 12)
>>> obs, rewards, dones, infos = venv.step(venv.action_space.sample()[None].repeat(4, axis=0))
>>> dones.tolist(), sorted(infos[0])
([True, True, True, True], ['TimeLimit.truncated', 'f', 'terminal_observation', 'x'])

:class:`ControlVecEnv` steps the control env's episodes (``qcar_gym/SeatSuspensionControl-v0``) in one batched call;
:class:`ContextDesignVecEnv` is the contextual env's (each episode at its own condition, one per-row call):

>>> from qcar_gym.envs.sb3 import ContextDesignVecEnv
>>> venv = ContextDesignVecEnv(num_envs=4, seed=0, penalty=250.0)
>>> venv.reset().shape
(4, 3)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from qcar_gym.utils.extras import require

_vec_env = require("stable_baselines3.common.vec_env", "qcar_gym.envs.sb3 (the stable-baselines3 adapter)")
VecEnv = _vec_env.VecEnv
VecEnvIndices = _vec_env.base_vec_env.VecEnvIndices

from qcar_gym.envs.context_task import ContextTask, context_info_row  # noqa: E402
from qcar_gym.envs.spaces import action_space, action_to_design, check_bounds  # noqa: E402
from qcar_gym.envs.vector_autoreset import check_num_envs  # noqa: E402


class SharedEvaluatorVecEnv(VecEnv):
    """SB3 ``VecEnv`` plumbing for adapters whose ``num_envs`` sub-envs share ONE batched evaluator (``self``).

    ``step_async`` stores the actions for ``step_wait`` (the subclass's batched evaluation); attribute and method
    access goes to the one evaluator, repeated per index; nothing is ever wrapped.
    """

    render_mode = None  # read by VecEnv.__init__ through get_attr

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def close(self) -> None:
        self.closed = True

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The adapter's attribute, once per index (all sub-envs share one evaluator)."""
        value = getattr(self, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the shared evaluator; only for all sub-envs at once."""
        if list(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"sub-envs share one evaluator: set_attr needs all indices, got {indices!r}")
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list:
        """Call a method of the shared evaluator once; its result is repeated per index."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


class DesignVecEnv(SharedEvaluatorVecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` one-step episodes: reward = -f(design of the action).

    Parameters
    ----------
    f : callable
        Batched objective ``f(X) -> (n,)`` for designs ``X`` ``(n, d)`` in PHYSICAL units inside ``bounds``.
    bounds : array-like (d, 2)
        The design box; actions ``Box(-1, 1, (d,), float32)`` map onto it affinely
        (:func:`~qcar_gym.envs.spaces.action_to_design`).
    num_envs : int
        Number of parallel episodes per step (>= 1).
    observation : array-like, 1-D, optional
        The constant context every env observes (default ``np.zeros(1, float32)``); the observation space is the
        float32 Box of that shape spanning the finite float32 range.
    seed : int, optional
        Seeds the action space's sampler (the only randomness here; :meth:`seed` before a reset does the same).

    Notes
    -----
    Every ``step`` evaluates ``f`` once on the ``(num_envs, d)`` mapped actions and returns
    ``obs`` (the context for all envs), ``rewards = -f`` as float32, ``dones`` all True and
    ``infos[i] = {"x": design (d,), "f": value, "terminal_observation": context, "TimeLimit.truncated": False}``.
    Actions outside ``[-1, 1]`` beyond float32 rounding raise ``ValueError`` (SB3's PPO/A2C/SAC/TD3 clip or
    squash them first). A non-finite or wrongly shaped ``f`` result raises ``ValueError``.
    """

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], bounds, num_envs: int, *,
                 observation=None, seed: int | None = None):
        if not callable(f):
            raise ValueError(f"f must be a callable f(X) -> (n,), got {f!r}")
        check_num_envs(num_envs)
        self.f = f
        self.bounds = check_bounds(bounds)
        obs = np.zeros(1, dtype=np.float32) if observation is None else np.asarray(observation, dtype=np.float32)
        if obs.ndim != 1 or obs.size == 0 or not np.isfinite(obs).all():
            raise ValueError(f"observation must be a non-empty finite 1-D array, got {observation!r}")
        self.context = obs
        big = np.finfo(np.float32).max
        obs_space = spaces.Box(low=-big, high=big, shape=obs.shape, dtype=np.float32)
        super().__init__(int(num_envs), obs_space, action_space(self.bounds.shape[0]))
        self.action_space.seed(seed)
        self._actions: np.ndarray | None = None
        self.closed = False

    @classmethod
    def from_problem(cls, prob, objective: str | None = None, num_envs: int = 1, *, penalty: float | None = None,
                     seed: int | None = None) -> DesignVecEnv:
        """Adapter for a problem (:class:`~qcar_gym.problems.base.Problem`): ``f = objective + penalty *
        violation`` (the design env's reward; ``penalty`` default the problem's ``default_penalty``, 0 without
        constraints), its box and its :meth:`~qcar_gym.problems.base.Problem.observation`."""
        from qcar_gym.envs.task import PenalisedObjective, check_penalty

        key = prob.canonical(objective)
        p = check_penalty(penalty, bool(prob.constraint_names))
        p = p if p is not None else prob.default_penalty(key)
        return cls(PenalisedObjective(prob, prob.metric_of(key), p), prob.bounds, num_envs,
                   observation=prob.observation(), seed=seed)

    # VecEnv API -----------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Observations ``(num_envs, len(context))``; a seed set by :meth:`seed` reseeds the action sampler."""
        if self._seeds[0] is not None:
            self.action_space.seed(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observations()

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_wait() called without step_async(actions)")
        actions, self._actions = self._actions, None
        X = action_to_design(actions, self.bounds, batched=True)
        if X.shape[0] != self.num_envs:
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.bounds.shape[0]}), got {X.shape}")
        values = np.asarray(self.f(X), dtype=np.float64)
        if values.shape != (self.num_envs,) or not np.isfinite(values).all():
            raise ValueError(f"f must return {self.num_envs} finite values, got {values!r}")
        infos = [{"x": X[i], "f": float(values[i]), "terminal_observation": self.context.copy(),
                  "TimeLimit.truncated": False} for i in range(self.num_envs)]
        return self._observations(), (-values).astype(np.float32), np.ones(self.num_envs, dtype=np.bool_), infos

    def _observations(self) -> np.ndarray:
        return np.tile(self.context, (self.num_envs, 1))


def make_sb3_vec_env(env_id: str = "qcar_gym/SeatSuspension-v0", num_envs: int = 1, *, seed: int | None = None,
                     **env_kwargs) -> DesignVecEnv:
    """:class:`DesignVecEnv` for a registered design env built with ``env_kwargs`` (its problem and objective; the
    reward is the env's, ``-(f + penalty * violation)``).

    Raises ``ValueError`` for an env that is not a qcar-gym design env, or whose problem draws a random instance
    per episode (pass ``road_kwargs={"seed": s}`` to fix an ISO 8608 road).
    """
    from qcar_gym.envs.design import SeatSuspensionEnv

    env = gym.make(env_id, **env_kwargs)
    base = env.unwrapped
    env.close()
    if not isinstance(base, SeatSuspensionEnv):
        raise ValueError(f"env_id must name a qcar-gym design env, got {env_id!r} ({type(base).__name__})")
    task = base.task
    if task.draws_instances:
        raise ValueError("the SB3 adapter needs a fixed problem, but this env draws a random problem instance "
                         "(a random ISO 8608 road) per episode; pass road_kwargs={'seed': s} to fix the road")
    return DesignVecEnv(task.objective_function(), task.bounds, num_envs, observation=task.observation, seed=seed)


class ContextDesignVecEnv(SharedEvaluatorVecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` contextual one-step episodes (observation: the normalised condition).

    Parameters
    ----------
    num_envs : int
        Parallel episodes per step (>= 1).
    seed : int, optional
        Sub-env ``i`` draws its conditions from ``numpy.random.default_rng(seed + i)`` (reseeded at a reset after
        :meth:`seed`, like SB3's own VecEnvs); the action sampler is seeded with ``seed``.
    problem, objective, condition_distribution, regret_info, penalty, info_metrics, **problem_kwargs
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
                 penalty: float | None = None, info_metrics=None, **problem_kwargs):
        check_num_envs(num_envs)
        if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        self.task = ContextTask(problem, objective, condition_distribution=condition_distribution,
                                regret_info=regret_info, penalty=penalty, info_metrics=info_metrics, **problem_kwargs)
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
        from qcar_gym.envs.control import SeatSuspensionControlVectorEnv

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


__all__ = ["ContextDesignVecEnv", "ControlVecEnv", "DesignVecEnv", "SharedEvaluatorVecEnv", "make_sb3_vec_env"]
