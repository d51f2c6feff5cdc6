"""Throughput of the ride problem's exact stationary evaluator against ``scipy.linalg.solve_continuous_lyapunov``
per design, on one core (CPU time of this process, so other load on the machine does not count).

    python experiments/scripts/bench_ride.py [--lyap-designs 200] [--repeat 3]

Prints designs/s of ``RideProblem.evaluate`` (metrics and constraints: one pass) for batches of 1, 100 and
10 000 random designs of the default ride problem, the same for the per-design Lyapunov baseline (the real
24-state road-relative model with the Wk filter appended for seat and head,
:func:`qcar_gym.metrics.stationary.lyapunov_metrics`), their ratio, and the largest relative difference between the two.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, set before numpy loads
    os.environ[_v] = "1"

import argparse  # noqa: E402

import numpy as np  # noqa: E402

import qcar_gym  # noqa: E402
from qcar_gym.metrics.stationary import STATIONARY_METRICS, lyapunov_metrics, stationary_metrics  # noqa: E402

from timing import best_cpu_time  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lyap-designs", type=int, default=200, help="designs timed through the baseline (200)")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats, best taken (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    prob = qcar_gym.make_problem("ride")
    p, q = prob.params, prob.scenario.q
    rng = np.random.default_rng(args.seed)
    lo, hi = prob.bounds.T
    X = lo + rng.random((10_000, 4)) * (hi - lo)
    stationary_metrics(p, X[:10], q)  # warm-up

    n_l = args.lyap_designs
    t_lyap = best_cpu_time(lambda: lyapunov_metrics(p, X[:n_l], q), 1)
    rate_lyap = n_l / t_lyap
    ref = lyapunov_metrics(p, X[:n_l], q)
    fast = stationary_metrics(p, X[:n_l], q)
    diff = max(float(np.max(np.abs(fast[k] / ref[k] - 1))) for k in STATIONARY_METRICS)

    print(f"solve_continuous_lyapunov baseline: {rate_lyap:10.1f} designs/s  ({n_l} designs, one at a time)")
    print(f"max relative difference closed form vs Lyapunov over {n_l} designs: {diff:.2e}")
    print(f"{'batch':>8} {'designs/s':>12} {'x lyapunov':>11}")
    for n in (1, 100, 10_000):
        reps = max(1, 200 // n) if n < 10_000 else 1
        # fresh designs for every call: the problem's one-batch memo must not serve a repeat
        batches = iter([lo + rng.random((n, 4)) * (hi - lo) for _ in range(reps * args.repeat)])

        def run():
            for _ in range(reps):
                B = next(batches)
                prob.evaluate(B)
                prob.constraints(B)  # same batch: served from the one pass

        t = best_cpu_time(run, args.repeat) / reps
        rate = n / t
        print(f"{n:8d} {rate:12.0f} {rate / rate_lyap:11.1f}")


if __name__ == "__main__":
    main()
