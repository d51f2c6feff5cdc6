"""Turn a one-step design environment into a batched objective over its action box (``f = -reward``)."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces


def _action_box(space) -> np.ndarray:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"action space {space!r}; allowed: a 1-D gymnasium.spaces.Box")
    bounds = np.stack([space.low.astype(float), space.high.astype(float)], axis=1)
    if not np.all(np.isfinite(bounds)):
        raise ValueError(f"action space {space!r} is unbounded; allowed: finite low/high")
    return bounds


def _check_one_step(terminated, truncated, what: str) -> None:
    if not np.all(np.logical_or(terminated, truncated)):
        raise ValueError(f"{what} did not end its episode after one step; allowed: one-step design envs")


def env_objective(env, *, seed: int = 0, **env_kwargs) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]:
    """Batched objective ``f(X) = -reward`` of a one-step design env, and its action box.

    Parameters
    ----------
    env : str, gymnasium.Env or gymnasium.vector.VectorEnv
        A registered id (made with ``gymnasium.make(env, **env_kwargs)``), an env, or a vector env. Each
        episode must end after one step (the reward of the action is the design's score).
    seed : int
        Seed of the first ``reset``; later resets continue the env's own random stream, so the objective
        is a deterministic function of the sequence of calls. It is the env's seed, not the optimiser's: on an
        env that draws a random road per episode, pass a different ``seed`` per run to vary the roads.
    **env_kwargs
        Passed to ``gymnasium.make`` (only with an id).

    Returns
    -------
    f : callable
        ``f(X (n, d)) -> (n,)``, ``X`` in action coordinates. A vector env steps ``num_envs`` rows at a time
        (resetting before each step); a last partial chunk is padded with copies of its last row whose results
        are discarded.
    bounds : ndarray (d, 2)
        The (single-env) action box, e.g. ``[-1, 1]^d``.

    Notes
    -----
    The env receives actions in its action space's dtype (``float32`` for ``SeatSuspension-v0``), so ``f``
    evaluates ``X`` rounded to that precision (about 1e-7 relative) while an optimiser's history records the
    ``float64`` ``X`` it asked for.
    """
    if isinstance(env, str):
        env = gym.make(env, **env_kwargs)
    elif env_kwargs:
        raise ValueError(f"env_kwargs {sorted(env_kwargs)} given with an env object; allowed only with an env id")
    state = {"seed": int(seed)}

    def next_seed():
        s, state["seed"] = state["seed"], None
        return s

    if isinstance(env, gym.vector.VectorEnv):
        bounds = _action_box(env.single_action_space)
        dtype, n_envs = env.single_action_space.dtype, env.num_envs

        def f(X: np.ndarray) -> np.ndarray:
            X = np.asarray(X, dtype=float)
            out = np.empty(X.shape[0])
            for start in range(0, X.shape[0], n_envs):
                chunk = X[start:start + n_envs]
                m = chunk.shape[0]
                if m < n_envs:
                    chunk = np.concatenate([chunk, np.repeat(chunk[-1:], n_envs - m, axis=0)])
                env.reset(seed=next_seed())
                _, reward, terminated, truncated, _ = env.step(chunk.astype(dtype))
                _check_one_step(terminated, truncated, "vector env")
                out[start:start + m] = -np.asarray(reward, dtype=float)[:m]
            return out

        return f, bounds

    if not isinstance(env, gym.Env):
        raise ValueError(f"env={env!r}; allowed: a Gymnasium id, gymnasium.Env or gymnasium.vector.VectorEnv")
    bounds = _action_box(env.action_space)
    dtype = env.action_space.dtype

    def f(X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        out = np.empty(X.shape[0])
        for i, x in enumerate(X):
            env.reset(seed=next_seed())
            _, reward, terminated, truncated, _ = env.step(x.astype(dtype))
            _check_one_step(terminated, truncated, "env")
            out[i] = -float(reward)
        return out

    return f, bounds
