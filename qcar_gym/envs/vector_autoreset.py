"""Autoreset and step bookkeeping shared by the batched one-step vector envs.

Both :class:`~qcar_gym.envs.design.SeatSuspensionVectorEnv` and
:class:`~qcar_gym.envs.contextual.SeatSuspensionContextVectorEnv` run episodes of ONE step,
evaluated for all sub-envs in one batched call, and reproduce :class:`gymnasium.vector.SyncVectorEnv`'s seeding,
``reset_mask`` and ``autoreset_mode`` semantics. That bookkeeping is written once here; a subclass supplies what
differs: how a batch is evaluated (:meth:`BatchedOneStepVectorEnv._evaluate`), how sub-envs start an episode
(:meth:`~BatchedOneStepVectorEnv._reset_envs`), what they observe (:meth:`~BatchedOneStepVectorEnv._observations`)
and any reset option besides ``reset_mask`` (:meth:`~BatchedOneStepVectorEnv._given_from_options`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space


def check_num_envs(num_envs) -> int:
    """``num_envs`` as an int; ``ValueError`` unless it is a positive integer (bools refused)."""
    if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    return int(num_envs)


def parse_autoreset_mode(autoreset_mode: AutoresetMode | str) -> AutoresetMode:
    """``autoreset_mode`` as an :class:`AutoresetMode`; ``ValueError`` listing the allowed values otherwise."""
    try:
        return AutoresetMode(autoreset_mode)
    except ValueError:
        raise ValueError(
            f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
        ) from None


def sub_env_seeds(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Per-sub-env seeds as ``SyncVectorEnv`` derives them: ``None``, ``seed + i`` for an int, or a list of ``n``."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return [int(seed) + i for i in range(n)]
    if isinstance(seed, (list, tuple)) and len(seed) == n:
        return list(seed)
    raise ValueError(f"seed must be None, an int or a list of {n} ints/None, got {seed!r}")


def scatter_info(infos: dict, columns: dict, idx: np.ndarray, n: int) -> dict:
    """Write batch info ``columns`` of sub-envs ``idx`` into Gymnasium vector ``infos`` (arrays + ``_key`` masks).

    Array columns hold one row per index; a scalar (or a dict of scalars) is shared by the group and is spread
    over it. Dtypes follow :meth:`gymnasium.vector.VectorEnv._add_info` (Python float -> float64, int -> int64).
    """
    for key, value in columns.items():
        if isinstance(value, dict):
            infos[key] = scatter_info(infos.get(key, {}), value, idx, n)
        else:
            col = value if isinstance(value, np.ndarray) else np.full(len(idx), value, dtype=type(value))
            if key not in infos:
                infos[key] = np.zeros((n, *col.shape[1:]), dtype=col.dtype)
            infos[key][idx] = col
        mask = infos.get(f"_{key}", np.zeros(n, dtype=np.bool_))
        mask[idx] = True
        infos[f"_{key}"] = mask
    return infos


class BatchedOneStepVectorEnv(VectorEnv):
    """Base of the vector envs whose episodes are one step, evaluated for all sub-envs in one batched call.

    ``reset`` seeds sub-env ``i`` of ``reset(seed=s)`` with ``s + i`` (each with its own generator in
    ``self._rngs``) and honours ``options["reset_mask"]``; ``step`` implements the three ``autoreset_mode`` s of
    Gymnasium (``SAME_STEP``: the step's infos go under ``infos["final_info"]``, the last observations under
    ``infos["final_obs"]``, and every stepped sub-env is reset in the same call; ``NEXT_STEP``: an ended sub-env
    is reset by the next step, reward 0, action ignored; ``DISABLED``: stepping an ended sub-env raises
    ``ValueError``). Subclasses call :meth:`_init_batch` in ``__init__`` and implement the hooks.
    """

    #: reset option keys besides ``"reset_mask"`` a subclass accepts (handed to :meth:`_given_from_options`)
    _extra_reset_options: tuple[str, ...] = ()

    def _init_batch(self, num_envs, autoreset_mode: AutoresetMode | str, single_action_space,
                    single_observation_space) -> None:
        """Set ``num_envs``, ``autoreset_mode``, ``metadata``, the spaces and the per-sub-env bookkeeping."""
        self.num_envs = check_num_envs(num_envs)
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.render_mode = None
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.single_action_space = single_action_space
        self.single_observation_space = single_observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._ended = np.zeros(self.num_envs, dtype=np.bool_)  # episode over, reset not yet done
        self._started = False

    # Hooks ----------------------------------------------------------------------------------------
    def _given_from_options(self, options: dict[str, Any]) -> Any:
        """What the extra reset ``options`` (keys of ``_extra_reset_options`` present) set; handed to
        :meth:`_reset_envs` as ``given``. The default accepts no extra option."""
        return None

    def _reset_envs(self, idx: np.ndarray, infos: dict, given: Any = None) -> dict:
        """Start new episodes in sub-envs ``idx`` (their ``self._ended`` cleared); reset infos go into ``infos``."""
        raise NotImplementedError

    def _evaluate(self, actions: np.ndarray, stepping: np.ndarray, rewards: np.ndarray, infos: dict) -> None:
        """Evaluate ``actions[stepping]``: write ``rewards[stepping]`` and scatter the step infos into ``infos``."""
        raise NotImplementedError

    def _observations(self) -> np.ndarray:
        """Current observations of all sub-envs, ``(num_envs, *single_observation_space.shape)``."""
        raise NotImplementedError

    # Reset ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset all sub-envs (or those of ``options["reset_mask"]``); seeds as in ``SyncVectorEnv``."""
        n = self.num_envs
        seeds = sub_env_seeds(seed, n)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        extra = {k: options.pop(k) for k in self._extra_reset_options if k in options}
        if options:
            allowed = " and ".join(repr(k) for k in ("reset_mask", *self._extra_reset_options))
            raise ValueError(f"reset options other than {allowed} are not supported, got keys {sorted(options)}")
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,) and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool ndarray of shape ({n},) with a True, got {mask!r}")
        given = self._given_from_options(extra)
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        infos = self._reset_envs(np.flatnonzero(mask), {}, given)
        self._started = True
        return self._observations(), infos

    def _rng(self, i: int) -> np.random.Generator:
        """Sub-env ``i``'s generator, seeded from OS entropy if it was never reset with a seed (as gymnasium does)."""
        if self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(None)[0]
        return self._rngs[i]

    # Step -----------------------------------------------------------------------------------------
    def step(self, actions):
        """Evaluate all actions in one batched evaluation; autoreset as in the class docstring."""
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        n = self.num_envs
        a = np.asarray(actions)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got shape {a.shape}")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(
                f"sub-envs {np.flatnonzero(self._ended).tolist()} have ended (autoreset_mode DISABLED): reset them "
                "with reset(options={'reset_mask': mask}) before stepping"
            )
        resetting = self._ended.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros(n, np.bool_)
        stepping = np.flatnonzero(~resetting)
        rewards = np.zeros(n, dtype=np.float64)
        step_infos: dict = {}
        if stepping.size:
            self._evaluate(a, stepping, rewards, step_infos)
        terminations = np.zeros(n, dtype=np.bool_)
        terminations[stepping] = True
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            obs_before = self._observations()
            final_obs = np.full(n, None, dtype=object)
            for i in stepping:
                final_obs[i] = obs_before[i].copy()
            infos = {"final_obs": final_obs, "_final_obs": terminations.copy(),
                     "final_info": step_infos, "_final_info": terminations.copy()}
            infos = self._reset_envs(stepping, infos)
        else:
            infos = self._reset_envs(np.flatnonzero(resetting), step_infos)
            self._ended = terminations.copy()
        return self._observations(), rewards, terminations, np.zeros(n, dtype=np.bool_), infos


__all__ = ["BatchedOneStepVectorEnv", "check_num_envs", "parse_autoreset_mode", "scatter_info", "sub_env_seeds"]
