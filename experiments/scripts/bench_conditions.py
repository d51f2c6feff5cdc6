"""Throughput of per-row conditions against a single-condition batch, in the same run (CPU time, one core).

    OMP_NUM_THREADS=1 python experiments/scripts/bench_conditions.py [--batch 10000] [--repeat 3]

For the ride problem (stationary evaluator) and the paper step problem (closed-form step metrics): designs/s of
``prob.evaluate(X)`` (its metrics that need no reference solve) at the problem's own condition, and of the same call with a different,
seeded random condition per row; the ratio per-row / single is the figure the README quotes.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

import qcar_gym

from timing import best_cpu_time


def _rate(fn, n: int, repeat: int) -> float:
    return n / best_cpu_time(fn, repeat)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"batch {args.batch}, best of {args.repeat}, CPU time (time.process_time)")
    for name in ("ride", "paper"):
        prob = qcar_gym.make_problem(name)
        b = prob.bounds
        # two batches taken in turn: the problem keeps its last batch (f then g in one pass), so every timed
        # call is a fresh evaluation
        batches = [b[:, 0] + rng.random((args.batch, 4)) * (b[:, 1] - b[:, 0]) for _ in range(2)]
        c = qcar_gym.condition_space(name).sample(rng, args.batch)
        cheap = [m for m in prob.metric_names if m not in prob.costly_metrics]  # J_mixed: a reference per mass
        turn = itertools.count()

        def f(conditions=None):
            return prob.evaluate(batches[next(turn) % 2], conditions=conditions, names=cheap)
        single = _rate(f, args.batch, args.repeat)
        per_row = _rate(lambda: f(c), args.batch, args.repeat)
        print(f"{name:>6}: single condition {single:10.0f} designs/s   per-row conditions {per_row:10.0f} designs/s"
              f"   ratio {per_row / single:.3f}")

if __name__ == "__main__":
    main()
