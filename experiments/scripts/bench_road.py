"""Throughput of the sampled-road evaluator (bump, ISO 8608 road) against a naive batched first-order-hold
recurrence on the same samples, one core.

    python experiments/scripts/bench_road.py [--naive-designs 2000] [--repeat 3]

The baseline is :func:`qcar_gym.model.simulate.simulate` (the exact 8x8 FOH recursion ``x_{k+1} = Phi x_k +
G0 u_k + G1 u_{k+1}`` vectorised over designs, chunks of 500) followed by the trapezoid metrics. Prints
designs/s (CPU time, ``time.process_time``) of ``road_metrics`` at batches of 100 and 10 000, the baseline's,
their ratio, and the largest relative difference between the two over the baseline's designs.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, set before numpy loads
    os.environ[_v] = "1"

import argparse  # noqa: E402

import numpy as np  # noqa: E402

import qcar_gym  # noqa: E402
from qcar_gym.metrics.definitions import METRICS, response_metrics  # noqa: E402
from qcar_gym.metrics.road import road_metrics  # noqa: E402
from qcar_gym.model.simulate import simulate  # noqa: E402

from timing import best_cpu_time  # noqa: E402


def naive(prob, X, chunk=500):
    parts = [response_metrics(simulate(prob.params, X[i : i + chunk], prob._z_r), prob.params.dt)
             for i in range(0, len(X), chunk)]
    return {k: np.concatenate([p[k] for p in parts]) for k in METRICS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--naive-designs", type=int, default=2000, help="designs timed through the baseline")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats, best taken (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    roads = [("bump", dict(road="bump")),
             ("ISO C 20 m/s seed 1", dict(road="iso8608", road_kwargs={"road_class": "C", "speed": 20, "seed": 1}))]
    for label, kw in roads:
        prob = qcar_gym.make_problem("paper", **kw)
        p, z_r = prob.params, prob._z_r
        lo, hi = prob.bounds.T
        X = lo + np.random.default_rng(args.seed).random((10_000, 4)) * (hi - lo)
        road_metrics(p, X[:50], z_r)  # warm-up
        n0 = args.naive_designs
        t_naive = best_cpu_time(lambda: naive(prob, X[:n0]), 1)
        ref, fast = naive(prob, X[:n0]), road_metrics(p, X[:n0], z_r)
        diff = max(float(np.max(np.abs(fast[k] / ref[k] - 1))) for k in METRICS)
        rate_naive = n0 / t_naive
        print(f"{label}: {p.t.size} samples; naive batched FOH recurrence {rate_naive:8.0f} designs/s; "
              f"max relative difference {diff:.1e} over {n0} designs")
        for n in (100, 10_000):
            t = best_cpu_time(lambda: road_metrics(p, X[:n], z_r), args.repeat)
            print(f"  batch {n:6d}: {n / t:8.0f} designs/s  ({n / t / rate_naive:5.1f} x naive)", flush=True)


if __name__ == "__main__":
    main()
