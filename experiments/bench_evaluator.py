"""Throughput of the paper-scenario evaluator against ``scipy.signal.lsim``, on one core.

    python experiments/bench_evaluator.py [--lsim-designs 30] [--repeat 3]

Prints designs/s of ``Problem.metrics`` for batches of 1, 100 and 10 000 random designs, the same for a
per-design ``scipy.signal.lsim`` baseline (exact first-order-hold simulation of the same model, then the same
metric formulas on its samples), their ratio, and the largest relative difference between the two.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, set before numpy loads
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

import qcar_gym  # noqa: E402
from qcar_gym.metrics import METRICS, crest_factor, trapezoid  # noqa: E402
from qcar_gym.model import IS, IT, IU, state_space  # noqa: E402


def lsim_metrics(prob: qcar_gym.Problem, x: np.ndarray) -> dict[str, float]:
    """Baseline: one design through ``scipy.signal.lsim`` (step road, linear interpolation = exact)."""
    p = prob.params
    A, B = state_space(p, x[None])
    A, B = A[0], B[0][:, None]
    # Outputs: a_t, a_s (rows of A), suspension and tyre deflection (the road enters TD through D).
    C = np.zeros((4, 8))
    C[0], C[1] = A[4 + IT], A[4 + IS]
    C[2, IS], C[2, IU] = 1.0, -1.0
    C[3, IU] = 1.0
    D = np.zeros((4, 1))
    D[0, 0], D[1, 0], D[3, 0] = B[4 + IT, 0], B[4 + IS, 0], -1.0
    t = p.t
    u = np.full_like(t, p.h)
    _, y, _ = signal.lsim((A, B, C, D), u, t, X0=np.zeros(8))
    a_t, a_s, sd, td = y.T
    dt = p.dt
    return {
        "HA": 0.5 * trapezoid(a_t**2, dt), "CF": float(crest_factor(a_t)), "SD": 0.5 * trapezoid(sd**2, dt),
        "TD": 0.5 * trapezoid(td**2, dt), "SMA": 0.5 * trapezoid(a_s**2, dt),
        "VDV": trapezoid(a_t**4, dt) ** 0.25,
    }


def best_time(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lsim-designs", type=int, default=30, help="designs timed through lsim (default 30)")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats, best taken (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    prob = qcar_gym.make_problem("paper")
    rng = np.random.default_rng(args.seed)
    lo, hi = prob.bounds.T
    X = lo + rng.random((10_000, 4)) * (hi - lo)
    prob.metrics(X[:10])  # warm-up

    n_l = args.lsim_designs
    t_lsim = best_time(lambda: [lsim_metrics(prob, x) for x in X[:n_l]], 1)
    rate_lsim = n_l / t_lsim
    ref = [lsim_metrics(prob, x) for x in X[:n_l]]
    fast = prob.metrics(X[:n_l])
    diff = max(abs(fast[k][i] / ref[i][k] - 1) for k in METRICS for i in range(n_l))

    print(f"scipy.signal.lsim baseline: {rate_lsim:10.1f} designs/s  ({n_l} designs, one at a time)")
    print(f"max relative difference closed form vs lsim+trapezoid over {n_l} designs: {diff:.2e}")
    print(f"{'batch':>8} {'designs/s':>12} {'x lsim':>10}")
    for n in (1, 100, 10_000):
        reps = max(1, 200 // n) if n < 10_000 else 1
        t = best_time(lambda: [prob.metrics(X[:n]) for _ in range(reps)], args.repeat) / reps
        rate = n / t
        print(f"{n:8d} {rate:12.0f} {rate / rate_lsim:10.0f}")


if __name__ == "__main__":
    main()
