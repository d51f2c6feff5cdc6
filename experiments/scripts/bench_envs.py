"""Steps per second of the design envs: batched vector env (and SB3 adapter) vs a loop over one single env.

Run: ``python experiments/scripts/bench_envs.py`` (options: ``--sizes 1 64 4096 --min-time 1.0 --objective mixed``).

For each N the baseline is, in the same run, N sequential ``reset`` + ``step`` calls of one
``gym.make("qcar_gym/SeatSuspension-v0")`` env (one evaluation per step); the vector env
(``gym.make_vec(..., vectorization_mode="vector_entry_point")``, SAME_STEP autoreset) does the same N episodes in
one ``step`` (one batched evaluation). Printed: env steps (= episodes = designs evaluated) per second, the
ratio vector / loop, the same for the SB3 adapter, and the batched evaluator alone (the floor of both).
"""

from __future__ import annotations

import argparse
import itertools
import time

import gymnasium as gym
import numpy as np

import qcar_gym
from qcar_gym.envs.sb3 import DesignVecEnv

ENV_ID = "qcar_gym/SeatSuspension-v0"


def _rate(run_once, steps_per_call: int, min_time: float) -> float:
    """Steps per CPU-second of ``run_once`` (called repeatedly for at least ``min_time`` CPU-s, after one
    warm-up)."""
    run_once()
    calls, start = 0, time.process_time()
    while True:
        run_once()
        calls += 1
        elapsed = time.process_time() - start
        if elapsed >= min_time:
            return calls * steps_per_call / elapsed


def _turns(batches: list[np.ndarray]):
    """A function returning the batches in turn: the problems keep their last batch (``f`` then ``g`` on the same
    designs cost one evaluation), so a timing that repeated one batch would measure that memo."""
    it = itertools.cycle(batches)
    return lambda: next(it)


def single_loop_rate(n: int, actions: list[np.ndarray], objective: str, min_time: float) -> float:
    env = gym.make(ENV_ID, objective=objective)
    env.reset(seed=0)
    batch = _turns(actions)

    def run():
        a = batch()
        for i in range(n):
            env.reset()
            env.step(a[i])

    return _rate(run, n, min_time)


def vector_rate(n: int, actions: list[np.ndarray], objective: str, min_time: float) -> float:
    envs = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", objective=objective)
    envs.reset(seed=0)
    batch = _turns(actions)
    return _rate(lambda: envs.step(batch()), n, min_time)


def sb3_rate(n: int, actions: list[np.ndarray], objective: str, min_time: float) -> float:
    venv = DesignVecEnv.from_problem(qcar_gym.make_problem("paper"), objective=objective, num_envs=n)
    venv.reset()
    batch = _turns(actions)
    return _rate(lambda: venv.step(batch()), n, min_time)


def evaluator_rate(n: int, actions: list[np.ndarray], objective: str, min_time: float) -> float:
    """The batched evaluation alone (``prob.objective`` on the mapped designs): the envs' floor."""
    from qcar_gym.envs.spaces import action_to_design

    prob = qcar_gym.make_problem("paper")
    f = prob.objective(objective)
    batch = _turns([action_to_design(a, prob.bounds, batched=True) for a in actions])
    return _rate(lambda: f(batch()), n, min_time)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 4096])
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds per measurement (default 1)")
    ap.add_argument("--objective", default="mixed", choices=qcar_gym.OBJECTIVES)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print(f"objective={args.objective}, paper preset, step road; steps/s = designs evaluated per second")
    print("steps per CPU-second (time.process_time); ratio = vector (or SB3) / loop; 'evaluator' = prob.objective alone on the batch")
    print(f"{'N':>6} {'loop steps/s':>13} {'vector steps/s':>15} {'ratio':>7} {'SB3 steps/s':>12} {'ratio':>7}"
          f" {'evaluator/s':>12}")
    for n in args.sizes:
        actions = [rng.uniform(-1, 1, (n, 4)).astype(np.float32) for _ in range(2)]
        loop = single_loop_rate(n, actions, args.objective, args.min_time)
        vec = vector_rate(n, actions, args.objective, args.min_time)
        sb3 = sb3_rate(n, actions, args.objective, args.min_time)
        ev = evaluator_rate(n, actions, args.objective, args.min_time)
        print(f"{n:>6} {loop:>13.0f} {vec:>15.0f} {vec / loop:>7.1f} {sb3:>12.0f} {sb3 / loop:>7.1f} {ev:>12.0f}")


if __name__ == "__main__":
    main()
