"""Designs per CPU-second of the co-design problem (``make_problem("codesign")``: objective and constraints in one
pass) against a per-design scipy route in the same run.

    python experiments/scripts/bench_codesign.py [--batch 1000,10000] [--baseline-designs 50] [--repeat 3]

One BLAS/OpenMP thread (set here before numpy loads; run it as a fresh process). Fresh seeded designs every
repeat (the problem keeps its last batch, so repeating a batch would time that memo). The baseline evaluates the
same LQR cost design by design with ``scipy.linalg.solve_discrete_are`` on the same sampled plants (discretised
in one batch, so the ratio is the Riccati solver's); its largest relative difference from the batched ``lqr_cost`` is printed beside the ratio.
Each figure is the best of ``--repeat`` CPU times (``time.process_time``), with user and sys seconds and the
peak RSS so far.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse  # noqa: E402
import datetime  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def designs(prob, n: int, rng: np.random.Generator) -> np.ndarray:
    lo, hi = prob.bounds[:, 0], prob.bounds[:, 1]
    return lo + (hi - lo) * rng.random((n, lo.size))


def timed(fn):
    """``(result, cpu_s, user_s, sys_s)`` of one call."""
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
    out = fn()
    t1, r1 = time.process_time(), resource.getrusage(resource.RUSAGE_SELF)
    return out, t1 - t0, r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime


def scipy_costs(prob, X: np.ndarray) -> np.ndarray:
    """``lqr_cost`` design by design with scipy's DARE and Lyapunov solvers (same plants and weights)."""
    from scipy.linalg import solve_discrete_are

    from qcar_gym.control.batched import sample_plants
    from qcar_gym.control.plant import continuous_model

    w = prob.weights
    model = continuous_model(prob.params, X, np.full(X.shape[0], prob.params.m), prob.actuator)
    out_w = np.array([1.0, w.rho_sd * (3.0 / prob.scenario.s_max) ** 2, 9.0 * w.rho_td])
    r = np.array([[w.rho_u / w.u_ref**2]])
    Phi, Gamma, Qd = sample_plants(model.A, model.B_u, model.B_w, w.dt)  # the same sampled plants
    costs = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        C = model.outputs[i]
        Q = C.T @ np.diag(out_w) @ C
        S = solve_discrete_are(Phi[i], Gamma[i][:, None], Q, r)
        costs[i] = np.trace(S @ Qd[i]) * prob.scenario.q
    return costs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", default="1000,10000", help="batch sizes, comma separated")
    parser.add_argument("--baseline-designs", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--actuator", default="suspension")
    args = parser.parse_args(argv)

    import qcar_gym

    prob = qcar_gym.make_problem("codesign", actuator=args.actuator)
    rng = np.random.default_rng(20261221)
    print(f"# bench_codesign {datetime.date.today()} {platform.processor() or platform.machine()} "
          f"python {platform.python_version()} numpy {np.__version__}; actuator {args.actuator}")
    prob.evaluate(designs(prob, 8, rng))  # imports and first-call set-up outside the timings
    rates = {}
    for n in (int(b) for b in args.batch.split(",")):
        runs = []
        for _ in range(args.repeat):
            X = designs(prob, n, rng)
            _, cpu, user, sys_s = timed(lambda: (prob.evaluate(X), prob.constraints(X)))
            runs.append((cpu, user, sys_s))
        cpu, user, sys_s = min(runs)
        rates[n] = n / cpu
        print(f"batched  n={n:>6}: {n / cpu:>10,.0f} designs/CPU-s  (user {user:.3f} s, sys {sys_s:.3f} s, "
              f"median {n / sorted(r[0] for r in runs)[len(runs) // 2]:,.0f}/s, "
              f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)")
    X = designs(prob, args.baseline_designs, rng)
    base, cpu, user, sys_s = timed(lambda: scipy_costs(prob, X))
    got = prob.evaluate(X)["lqr_cost"]
    base_rate = X.shape[0] / cpu
    print(f"scipy    n={X.shape[0]:>6}: {base_rate:>10,.0f} designs/CPU-s  (user {user:.3f} s, sys {sys_s:.3f} s); "
          f"largest relative difference {np.max(np.abs(got - base) / np.abs(base)):.1e}")
    for n, rate in rates.items():
        print(f"ratio batched n={n} / scipy: {rate / base_rate:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
