"""Env-steps per CPU-second of ``qcar_gym/SeatSuspensionControl-v0`` against Gymnasium's CartPole-v1, same run.

    python experiments/scripts/bench_control.py [--num-envs 4096] [--single-steps 20000] [--vector-steps 300]
                                                [--repeat 5] [--variants]

One BLAS/OpenMP thread (set here before numpy loads; run it as a fresh process). Each figure is the best of
``--repeat`` runs of CPU time (``time.process_time``, user + sys of this process; the least disturbed run on a
shared machine), with the median beside it. Single envs come from ``gym.make`` (its wrappers included) and
step with a fixed action, resetting when an episode ends; vector envs from ``gym.make_vec(...,
vectorization_mode="vector_entry_point")`` (autoreset, ``num_envs`` env-steps per call). Printed per line:
env-steps per CPU-s (best, median), the user and sys seconds of the best run, and the peak RSS so far; then the
ratios control / CartPole. ``--variants`` adds the seat, semi-active and sensors variants.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse  # noqa: E402
import datetime  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import qcar_gym  # noqa: E402, F401  # registers the env ids

ENV_ID = "qcar_gym/SeatSuspensionControl-v0"


def _measure(run, steps: int, repeat: int) -> dict:
    """Best and median env-steps per CPU-s of ``run()`` (``steps`` env-steps each), user/sys of the best run."""
    run()  # warm-up
    rows = []
    for _ in range(repeat):
        t0 = os.times()
        c0 = time.process_time()
        run()
        cpu = time.process_time() - c0
        t1 = os.times()
        rows.append((cpu, t1.user - t0.user, t1.system - t0.system))
    best = min(rows)
    return {"best": steps / best[0], "median": steps / float(np.median([r[0] for r in rows])),
            "user": best[1], "sys": best[2], "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def single_run(env_id: str, steps: int, action, **kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)

    def run():
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
    return run


def vector_run(env_id: str, num_envs: int, steps: int, actions, **kwargs):
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    envs.reset(seed=0)

    def run():
        for _ in range(steps):
            envs.step(actions)
    return run


def _machine() -> str:
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, check=False).stdout.strip() or "?"
    except OSError:
        commit = "?"
    return (f"{datetime.datetime.now().isoformat(timespec='seconds')}  {platform.node()}  {cpu}  "
            f"{os.cpu_count()} logical CPUs  python {platform.python_version()}  numpy {np.__version__}  "
            f"gymnasium {gym.__version__}  commit {commit}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--single-steps", type=int, default=20_000)
    ap.add_argument("--vector-steps", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--variants", action="store_true", help="also the seat, semi-active and sensors variants")
    args = ap.parse_args(argv)
    n, rep = args.num_envs, args.repeat
    print(_machine())
    print(f"one thread (OPENBLAS/OMP/MKL_NUM_THREADS=1); best of {rep} CPU-time runs; single env "
          f"{args.single_steps} steps, vector env {args.vector_steps} steps x {n} envs")
    header = f"{'env':<44} {'steps/CPU-s':>13} {'(median)':>13} {'user s':>8} {'sys s':>7} {'peak RSS MB':>12}"
    print(header)
    results = {}

    def report(name, run, steps):
        r = _measure(run, steps, rep)
        results[name] = r
        print(f"{name:<44} {r['best']:13,.0f} {r['median']:13,.0f} {r['user']:8.3f} {r['sys']:7.3f} "
              f"{r['rss_mb']:12.1f}")

    zero1 = np.zeros(1, dtype=np.float32)
    zeros = np.zeros((n, 1), dtype=np.float32)
    report("CartPole-v1 single", single_run("CartPole-v1", args.single_steps, 1), args.single_steps)
    report(f"CartPole-v1 vector ({n})", vector_run("CartPole-v1", n, args.vector_steps, np.ones(n, np.int64)),
           args.vector_steps * n)
    report("SeatSuspensionControl-v0 single", single_run(ENV_ID, args.single_steps, zero1), args.single_steps)
    report(f"SeatSuspensionControl-v0 vector ({n})", vector_run(ENV_ID, n, args.vector_steps, zeros),
           args.vector_steps * n)
    if args.variants:
        for kw in (dict(actuator="seat"), dict(actuator="semi-active"), dict(observation="sensors")):
            label = ",".join(f"{k}={v}" for k, v in kw.items())
            report(f"  {label} single", single_run(ENV_ID, args.single_steps, zero1, **kw), args.single_steps)
            report(f"  {label} vector ({n})", vector_run(ENV_ID, n, args.vector_steps, zeros, **kw),
                   args.vector_steps * n)
    c_single = results["SeatSuspensionControl-v0 single"]["best"]
    c_vector = results[f"SeatSuspensionControl-v0 vector ({n})"]["best"]
    p_single = results["CartPole-v1 single"]["best"]
    p_vector = results[f"CartPole-v1 vector ({n})"]["best"]
    print(f"ratio control / CartPole: single {c_single / p_single:.3f}, vector {c_vector / p_vector:.3f}; "
          f"control vector / control single {c_vector / c_single:.1f}")
    print(f"targets: single >= 20,000 steps/CPU-s: {'met' if c_single >= 20_000 else 'NOT met'}; "
          f"vector ({n}) >= 1,000,000: {'met' if c_vector >= 1_000_000 else 'NOT met'}")


if __name__ == "__main__":
    main()
