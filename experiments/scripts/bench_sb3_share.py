"""Share of stable-baselines3 PPO's CPU time spent in the env: ``--n-envs`` standard single
``qcar_gym/SeatSuspension-v0`` envs (``gym.make``, wrappers included) in SB3's ``DummyVecEnv``, against the same
PPO on the batched adapter (``qcar_gym.envs.sb3.make_sb3_vec_env``) in the same run.

    python experiments/scripts/bench_sb3_share.py [--n-envs 8] [--steps 8192] [--objective mixed]

One BLAS/OpenMP/torch thread (set before numpy and torch load). CPU time (``time.process_time``): the whole
``learn`` call and, inside it, the vec env's ``step_wait`` (where the envs step and reset), after a warm-up
``learn`` of one rollout. Needs the ``rl`` extra.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse  # noqa: E402
import time  # noqa: E402

import gymnasium as gym  # noqa: E402

import qcar_gym  # noqa: E402
from qcar_gym.utils.extras import require  # noqa: E402

ENV_ID = "qcar_gym/SeatSuspension-v0"


def env_share(venv, steps: int, n_steps: int) -> tuple[float, float]:
    """``(total, in_env)`` CPU seconds of PPO learning ``steps`` env-steps on ``venv``."""
    require("stable_baselines3", "bench_sb3_share.py")
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    cls = type(venv)
    spent = [0.0]
    original = cls.step_wait

    def timed(self):
        t0 = time.process_time()
        out = original(self)
        spent[0] += time.process_time() - t0
        return out

    cls.step_wait = timed
    try:
        model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=256, seed=0, device="cpu")
        model.learn(n_steps * venv.num_envs)  # warm-up: imports, first allocations
        spent[0] = 0.0
        t0 = time.process_time()
        model.learn(steps)
        return time.process_time() - t0, spent[0]
    finally:
        cls.step_wait = original


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=8192, help="env-steps of the timed learn call (default 8192)")
    ap.add_argument("--objective", default="mixed", choices=qcar_gym.OBJECTIVES)
    args = ap.parse_args(argv)
    require("stable_baselines3", "bench_sb3_share.py")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from qcar_gym.envs.sb3 import make_sb3_vec_env

    n_steps = max(1, 2048 // args.n_envs)
    single = make_vec_env(lambda: gym.make(ENV_ID, objective=args.objective), n_envs=args.n_envs, seed=0,
                          vec_env_cls=DummyVecEnv)
    batched = make_sb3_vec_env(ENV_ID, num_envs=args.n_envs, seed=0, objective=args.objective)
    print(f"PPO (MlpPolicy, n_steps {n_steps}, batch 256), {args.n_envs} envs, {args.steps} env-steps; CPU time")
    for label, venv in (("DummyVecEnv of single envs", single), ("batched adapter (make_sb3_vec_env)", batched)):
        total, in_env = env_share(venv, args.steps, n_steps)
        print(f"{label:36} {total:7.2f} CPU-s, in the env {in_env:6.2f} CPU-s = {100 * in_env / total:5.1f} %")


if __name__ == "__main__":
    main()
