"""The amortised track's ``rl`` method: PPO (stable-baselines3) trained on the contextual design env, the
deterministic policy's designs at the test conditions at checkpoints of the training."""

from __future__ import annotations

import numpy as np

from qcar_gym.utils.extras import require

from experiments.config.amortised import AmortisedSpec
from experiments.tracks.amortised.held_out import CURVE_FRACTIONS, HeldOutSet, curve_point


def run_rl(test: HeldOutSet, spec: AmortisedSpec, seed: int, options: dict) -> tuple[list, np.ndarray]:
    """PPO on the contextual env for ``budget`` env steps; the deterministic policy's designs at checkpoints.

    The env is :class:`qcar_gym.envs.sb3.ContextDesignVecEnv` (conditions drawn from the track's space, reward
    the test set's penalised objective), its rewards divided by the median ``|reward|`` of the first step (PPO's
    value function then sees rewards of order 1). Raises :class:`~qcar_gym.utils.extras.MissingExtraError`
    without the ``rl`` extra."""
    require("stable_baselines3", "the amortised track's rl method")
    from optimizers.rl import torch_sandbox

    with torch_sandbox():
        return _train(test, spec, seed, options)


def _train(test: HeldOutSet, spec: AmortisedSpec, seed: int, options: dict) -> tuple[list, np.ndarray]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from qcar_gym.envs.sb3 import ContextDesignVecEnv
    from qcar_gym.envs.spaces import action_to_design

    class ScaledRewards(VecEnvWrapper):
        """Rewards divided by the median ``|reward|`` of the first step (fixed from then on)."""

        scale = None

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            if self.scale is None:
                med = float(np.median(np.abs(rewards)))
                self.scale = med if med > 0 else 1.0
            return obs, (rewards / self.scale).astype(np.float32), dones, infos

    n_envs = int(options.get("n_envs", 16))
    rollouts = int(options.get("rollouts", 32))
    n_steps = max(1, spec.budget // (n_envs * rollouts))
    per_update = n_envs * n_steps
    updates = spec.budget // per_update
    sb3_seed = seed % 2**32  # SB3 / torch take 32-bit seeds
    env = ScaledRewards(ContextDesignVecEnv(n_envs, spec.problem, test.objective, seed=sb3_seed,
                                            condition_distribution=test.space, penalty=test.penalty))
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=max(2, per_update // 4), seed=sb3_seed, verbose=0,
                learning_rate=float(options.get("learning_rate", 3e-3)), n_epochs=int(options.get("n_epochs", 10)),
                gamma=0.0, gae_lambda=1.0, device="cpu",
                policy_kwargs={"net_arch": list(options.get("net_arch", (64, 64))),
                               "log_std_init": float(options.get("log_std_init", -0.5))})
    obs_test = test.space.normalise(test.columns)
    marks = sorted({max(1, int(round(fr * updates))) for fr in CURVE_FRACTIONS})
    curve, done, X = [], 0, None
    for mark in marks:
        model.learn(total_timesteps=(mark - done) * per_update, reset_num_timesteps=done == 0)
        done = mark
        A, _ = model.predict(obs_test, deterministic=True)
        X = action_to_design(np.clip(np.asarray(A, dtype=float), -1, 1), test.base.bounds, batched=True)
        curve.append(curve_point(test, done * per_update, X))
    return curve, X


__all__ = ["run_rl"]
