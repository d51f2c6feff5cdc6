"""Throughput of the paper-scenario evaluator against ``scipy.signal.lsim``, under default and one-thread BLAS.

    python experiments/scripts/bench_evaluator.py [--lsim-designs 30] [--repeat 3]

Run it WITHOUT ``OMP_NUM_THREADS``/``OPENBLAS_NUM_THREADS`` set to see what users get. Prints, for batches of
1, 100 and 10 000 random designs of ``Problem.metrics``: designs per wall-clock second and per CPU second
(``time.process_time``, all threads of the process) under the BLAS threading the process started with
("default": a fresh process with the environment as given) and with ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``
and ``MKL_NUM_THREADS`` set to 1 ("1 thread": a fresh process too); the rate of a per-design
``scipy.signal.lsim`` baseline (exact first-order-hold simulation of the same model, then the same metric
formulas on its samples) and the ratio against it; and the largest relative difference between the two.
On a shared machine the CPU-time rates are the comparable figures.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import time

import numpy as np
from scipy import signal

import qcar_gym
from qcar_gym.metrics.definitions import METRICS, crest_factor, trapezoid
from qcar_gym.model.state_space import IS, IT, IU, state_space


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


def best_time(fn, repeat: int) -> tuple[float, float]:
    """Best (wall, CPU) seconds of ``repeat`` calls (CPU: ``time.process_time``, every thread)."""
    wall = cpu = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def rates(prob, X, repeat: int) -> dict[int, tuple[float, float]]:
    """Designs per wall second and per CPU second of ``prob.metrics`` at batch 1, 100 and 10 000."""
    out = {}
    for n in (1, 100, 10_000):
        reps = max(1, 200 // n) if n < 10_000 else 1
        # the two halves of X in turn (the problem keeps its last batch: repeating one would time that memo)
        turn = itertools.count()
        wall, cpu = best_time(lambda: [prob.metrics(X[(k := next(turn) % 2) * n:(k + 1) * n]) for _ in range(reps)],
                              repeat)
        out[n] = (n * reps / wall, n * reps / cpu)
    return out


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _designs(prob, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = prob.bounds.T
    return lo + rng.random((20_000, 4)) * (hi - lo)


def _measure_in_child(one_thread: bool, args) -> dict[int, tuple[float, float]]:
    """Rates measured in a fresh interpreter (BLAS reads its thread count when it loads)."""
    env = dict(os.environ)
    for v in _THREAD_VARS:
        if one_thread:
            env[v] = "1"
    cmd = [sys.executable, __file__, "--child", "--repeat", str(args.repeat), "--seed", str(args.seed)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return {int(k): tuple(v) for k, v in json.loads(out.splitlines()[-1]).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lsim-designs", type=int, default=30, help="designs timed through lsim (default 30)")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats, best taken (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()

    prob = qcar_gym.make_problem("paper")
    X = _designs(prob, args.seed)
    prob.metrics(X[:10])  # warm-up
    if args.child:
        print(json.dumps(rates(prob, X, args.repeat)))
        return

    n_l = args.lsim_designs
    _, t_lsim = best_time(lambda: [lsim_metrics(prob, x) for x in X[:n_l]], 1)
    rate_lsim = n_l / t_lsim
    ref = [lsim_metrics(prob, x) for x in X[:n_l]]
    fast = prob.metrics(X[:n_l])
    diff = max(abs(fast[k][i] / ref[i][k] - 1) for k in METRICS for i in range(n_l))

    default = _measure_in_child(False, args)
    single = _measure_in_child(True, args)
    given = {v: os.environ.get(v, "unset") for v in _THREAD_VARS}
    print(f"default = this environment ({given}); 1 thread = the same with all three set to 1; "
          f"{os.cpu_count()} CPUs")
    print(f"scipy.signal.lsim baseline: {rate_lsim:10.1f} designs per CPU-s ({n_l} designs, one at a time)")
    print(f"max relative difference closed form vs lsim+trapezoid over {n_l} designs: {diff:.2e}")
    print(f"{'batch':>8} {'default: /wall-s':>17} {'/CPU-s':>10} {'1 thread: /wall-s':>18} {'/CPU-s':>10} "
          f"{'x lsim (CPU, default)':>22}")
    for n in default:
        (wd, cd), (w1, c1) = default[n], single[n]
        print(f"{n:8d} {wd:17.0f} {cd:10.0f} {w1:18.0f} {c1:10.0f} {cd / rate_lsim:22.0f}")


if __name__ == "__main__":
    main()
