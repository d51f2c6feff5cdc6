"""``rl``: a stable-baselines3 policy (PPO by default, SAC as an option) trained on the one-step design env."""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
import random
import threading

import numpy as np

from .base import Optimizer
from .checks import is_int, is_real
from .feasibility import deb_scalar
from .registry import register
from .seeding import child_seed

_ALGOS = ("ppo", "sac")
#: Largest buffer (PPO's rollout buffer, SAC's replay buffer) an ``rl`` run may allocate, in bytes.
MAX_BUFFER_BYTES = 2 * 1024**3
_RL_EXTRA = 'optimizer "rl" needs torch and stable-baselines3: pip install "qcar-gym[rl]"'


@dataclasses.dataclass(frozen=True)
class RLOptions:
    """Options of ``rl``.

    Attributes
    ----------
    algo : str
        ``"ppo"`` (default) or ``"sac"``.
    n_envs : int
        Designs per env step (default 16); fewer when the budget is smaller than ``n_envs + 1``.
    n_steps : int or None
        PPO rollout length per env; ``None`` (default): ``max(1, (budget - 1) // (n_envs * rollouts))``.
    rollouts : int
        Target number of PPO updates when ``n_steps`` is ``None`` (default 16).
    learning_rate : float
        Adam step size (default 1e-2, about 30x SB3's 3e-4: a budget of a few thousand evaluations allows
        only a few hundred gradient steps; tuned on a 4-D sphere and J_mixed, see the README).
    net_arch : tuple of int
        Hidden layers of the policy and value/Q networks (default ``(32, 32)``; SB3's is ``(64, 64)``).
    log_std_init : float
        Initial log standard deviation of the Gaussian policy (default 0.0, SB3's PPO default: std 1 on
        the ``[-1, 1]`` action scale; SAC uses SB3's ``-3``-clamped squashed Gaussian and ignores it).
    reward_scale : float or None
        Reward = ``-f / reward_scale``; ``None`` (default): the median ``|f|`` of the first batch.
    """

    algo: str = "ppo"
    n_envs: int = 16
    n_steps: int | None = None
    rollouts: int = 16
    learning_rate: float = 1e-2
    net_arch: tuple = (32, 32)
    log_std_init: float = 0.0
    reward_scale: float | None = None

    def __post_init__(self):
        if self.algo not in _ALGOS:
            raise ValueError(f"algo={self.algo!r}; allowed: {list(_ALGOS)}")
        if not is_int(self.n_envs) or self.n_envs < 2:
            raise ValueError(f"n_envs={self.n_envs!r}; allowed: an int >= 2")
        if self.n_steps is not None and (not is_int(self.n_steps) or self.n_steps < 1):
            raise ValueError(f"n_steps={self.n_steps!r}; allowed: None or an int >= 1")
        if not is_int(self.rollouts) or self.rollouts < 1:
            raise ValueError(f"rollouts={self.rollouts!r}; allowed: an int >= 1")
        lr = self.learning_rate
        if not is_real(lr) or not 0.0 < lr < np.inf:
            raise ValueError(f"learning_rate={lr!r}; allowed: a float > 0")
        if not isinstance(self.net_arch, tuple) or not all(is_int(h) and h >= 1 for h in self.net_arch):
            raise ValueError(f"net_arch={self.net_arch!r}; allowed: a tuple of ints >= 1")
        if not isinstance(self.log_std_init, numbers.Real) or not np.isfinite(self.log_std_init):
            raise ValueError(f"log_std_init={self.log_std_init!r}; allowed: a finite float")
        rs = self.reward_scale
        if rs is not None and (not is_real(rs) or not 0.0 < rs < np.inf):
            raise ValueError(f"reward_scale={rs!r}; allowed: None or a float > 0")


@dataclasses.dataclass(frozen=True)
class RLPlan:
    """How a budget is split: ``train`` evaluations in env steps, then ``final`` of the trained policy."""

    n_envs: int
    n_steps: int
    updates: int
    train: int
    final: int


def plan_budget(budget: int, options: RLOptions) -> RLPlan:
    """Split ``budget`` into whole training batches and at least one final evaluation (``train + final == budget``).

    PPO trains ``updates`` rollouts of ``n_envs * n_steps`` env steps, SAC ``updates`` env steps of
    ``n_envs``; ``updates`` is the largest count leaving at least one evaluation for the final policy.
    Budgets too small for one batch of two envs train nothing (the final evaluations then sample the
    initial policy).
    """
    n_envs = min(options.n_envs, budget - 1)
    if n_envs < 2:
        return RLPlan(n_envs=0, n_steps=0, updates=0, train=0, final=budget)
    if options.algo == "ppo":
        n_steps = options.n_steps or max(1, (budget - 1) // (n_envs * options.rollouts))
    else:
        n_steps = 1
    per_update = n_envs * n_steps
    updates = (budget - 1) // per_update
    if updates == 0:
        return RLPlan(n_envs=0, n_steps=0, updates=0, train=0, final=budget)
    return RLPlan(n_envs=n_envs, n_steps=n_steps, updates=updates, train=updates * per_update,
                  final=budget - updates * per_update)


def buffer_bytes(plan: RLPlan, options: RLOptions, budget: int, dim: int, obs_dim: int = 1) -> int:
    """Bytes of the buffer SB3 allocates for this plan (float32 entries, as SB3 stores them).

    PPO's ``RolloutBuffer``: ``n_envs * n_steps`` rows of observation, action and six scalars (reward,
    return, episode start, value, log-probability, advantage). SAC's ``ReplayBuffer`` (``buffer_size`` =
    the budget): rows of observation, next observation, action and three scalars (reward, done, timeout).
    """
    if options.algo == "ppo":
        rows = max(plan.n_envs, 2) * max(plan.n_steps, 1)
        return 4 * rows * (obs_dim + dim + 6)
    return 4 * max(budget, 1) * (2 * obs_dim + dim + 3)


def check_buffer(plan: RLPlan, options: RLOptions, budget: int, dim: int) -> None:
    """Refuse a plan whose SB3 buffer would exceed :data:`MAX_BUFFER_BYTES` (before anything is allocated)."""
    need = buffer_bytes(plan, options, budget, dim)
    if need > MAX_BUFFER_BYTES:
        what = (f"PPO's rollout buffer of n_envs * n_steps = {max(plan.n_envs, 2)} * {max(plan.n_steps, 1)} rows"
                if options.algo == "ppo" else f"SAC's replay buffer of budget = {budget} rows")
        hint = "a smaller budget, or larger rollouts / a smaller n_steps" if options.algo == "ppo" \
            else "a smaller budget"
        raise ValueError(f"rl with budget={budget} would allocate {need / 1024**3:.3g} GiB for {what}; "
                         f"the limit is {MAX_BUFFER_BYTES / 1024**3:.3g} GiB (optimizers.rl.MAX_BUFFER_BYTES): "
                         f"use {hint}")


def _require_rl_extra():
    """Import torch and SB3, or raise ``ImportError`` naming the ``rl`` extra."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as error:
        raise ImportError(f"{_RL_EXTRA} ({error})") from error


# SB3 seeds and draws from process-wide random states (numpy, python, torch) and torch's thread count is
# process-wide too: RL runs in threads of one process (a Dask worker's, say) take turns, so each run sees
# only its own seed and leaves the caller's state as it found it.
_GLOBAL_STATE_LOCK = threading.Lock()


@contextlib.contextmanager
def torch_sandbox():
    """One RL run at a time per process: one torch thread, and the numpy/python/torch global RNG states
    restored afterwards (SB3 seeds them)."""
    with _GLOBAL_STATE_LOCK, _saved_global_state():
        yield


@contextlib.contextmanager
def _saved_global_state():
    import torch

    np_state, py_state, th_state, threads = np.random.get_state(), random.getstate(), torch.get_rng_state(), \
        torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
        torch.set_rng_state(th_state)
        random.setstate(py_state)
        np.random.set_state(np_state)


class _ScaledObjective:
    """``s / scale`` for the reward, the scale fixed from the first batch when not given.

    ``s = f`` unconstrained; with constraints Deb's penalty-free scalar (:mod:`optimizers.feasibility`)
    against the worst feasible ``f`` of everything evaluated so far (0 before the first feasible design).
    """

    def __init__(self, objective, scale: float | None):
        self._objective = objective
        self.scale = scale
        self.worst_feasible: float | None = None

    def __call__(self, X):
        if self._objective.constrained:
            ev = self._objective.evaluate(X)
            feasible = ev.violation <= 0.0
            if feasible.any():
                worst = float(ev.f[feasible].max())
                self.worst_feasible = worst if self.worst_feasible is None else max(self.worst_feasible, worst)
            fX = deb_scalar(ev.f, ev.violation, 0.0 if self.worst_feasible is None else self.worst_feasible)
        else:
            fX = self._objective(X)
        if self.scale is None:
            med = float(np.median(np.abs(fX)))
            self.scale = med if med > 0.0 else 1.0
        return fX / self.scale


@register("rl")
class ReinforcementLearning(Optimizer):
    """A stable-baselines3 agent learning a design on the one-step env (``qcar_gym.envs.sb3.DesignVecEnv``).

    Each env step evaluates ``n_envs`` designs (the agent's actions in ``[-1, 1]^d``, mapped affinely onto the
    box by :func:`qcar_gym.envs.spaces.action_to_design`); reward ``-f / reward_scale``, every step ends the
    episode; the observation is the adapter's constant one. The budget is split by :func:`plan_budget`: whole
    training batches, then the rest (>= 1) on the trained policy: its deterministic (mean) action first, then
    stochastic samples of it, so ``nfev == budget``.

    Defaults: PPO (Schulman et al. 2017) with SB3's defaults except: ``n_steps`` from the budget (about
    ``rollouts = 16`` updates), ``batch_size`` a quarter of the rollout, ``learning_rate`` 1e-2, small nets
    ``(32, 32)``, ``gamma`` irrelevant (one-step episodes). SAC (Haarnoja et al. 2018): SB3's defaults except
    ``learning_starts = n_envs``, ``batch_size`` 64, ``gradient_steps`` 4 per env step, ``buffer_size`` the
    budget, same nets and learning rate. Seeding: an int drawn from the run's Generator seeds SB3
    (``seed=``, i.e. ``set_random_seed``) and the adapter; numpy's, python's and torch's global RNG states are
    saved and restored around the run, and torch uses one thread during it.

    Constraints: the reward is ``-s / reward_scale`` with ``s`` Deb's penalty-free scalar (feasible: ``f``;
    infeasible: the worst feasible ``f`` seen so far plus the total violation), so the reward of an
    infeasible design moves as the run finds worse feasible ones. SB3's logger is replaced by one with no
    outputs (its default creates an ``SB3-<timestamp>`` folder in the temp dir on every ``learn``). A budget
    whose SB3 buffer would exceed :data:`MAX_BUFFER_BYTES` is refused before anything is built. torch and
    stable-baselines3 are the ``rl`` extra (``pip install "qcar-gym[rl]"``), imported only by a run.
    """

    constraint_handling = "Deb's penalty-free scalar as the reward"

    requires = ("torch", "stable_baselines3")

    Options = RLOptions

    def run(self, objective) -> str | None:
        plan = plan_budget(self.budget, self.options)
        check_buffer(plan, self.options, self.budget, self.dim)
        _require_rl_extra()
        seed = child_seed(self.rng)
        with torch_sandbox():
            return self._run(objective, plan, seed)

    def _make_model(self, env, plan: RLPlan, seed: int):
        from stable_baselines3 import PPO, SAC
        from stable_baselines3.common.logger import Logger

        model = self._build_model(PPO, SAC, env, plan, seed)
        model.set_logger(Logger(folder=None, output_formats=[]))  # writes nothing, creates no folder
        return model

    def _build_model(self, PPO, SAC, env, plan: RLPlan, seed: int):
        o = self.options
        arch = list(o.net_arch)
        if o.algo == "ppo":
            n_steps = max(plan.n_steps, 1)  # a plan without training still builds the (initial) policy
            rollout = max(plan.n_envs, 2) * n_steps
            batch = next(rollout // m for m in (4, 3, 2, 1) if rollout % m == 0 and rollout // m >= 2)
            return PPO("MlpPolicy", env, learning_rate=o.learning_rate, n_steps=n_steps, batch_size=batch,
                       policy_kwargs={"net_arch": {"pi": arch, "vf": arch}, "log_std_init": o.log_std_init},
                       seed=seed, device="cpu", verbose=0)
        return SAC("MlpPolicy", env, learning_rate=o.learning_rate, learning_starts=max(plan.n_envs, 2), batch_size=64,
                   gradient_steps=4, buffer_size=max(self.budget, 1), policy_kwargs={"net_arch": arch},
                   seed=seed, device="cpu", verbose=0)

    def _run(self, objective, plan: RLPlan, seed: int) -> str | None:
        from qcar_gym.envs.sb3 import DesignVecEnv
        from qcar_gym.envs.spaces import action_to_design

        scaled = _ScaledObjective(objective, self.options.reward_scale)
        env = DesignVecEnv(scaled, self.bounds, max(plan.n_envs, 2), seed=seed)
        model = self._make_model(env, plan, seed)
        if plan.train:
            model.learn(total_timesteps=plan.train)
        obs = env.reset()
        obs0 = np.asarray(obs)[:1]
        mean, _ = model.predict(obs0, deterministic=True)
        actions = [np.asarray(mean, dtype=float).reshape(1, -1)]
        if plan.final > 1:
            samples, _ = model.predict(np.repeat(obs0, plan.final - 1, axis=0), deterministic=False)
            actions.append(np.asarray(samples, dtype=float).reshape(plan.final - 1, -1))
        A = np.clip(np.concatenate(actions), -1.0, 1.0)
        objective(action_to_design(A, self.bounds, batched=True))
        env.close()
        return None
