"""Cost of recovering from a worker process that dies mid-sweep, against the same sweep without a crash.

    python experiments/scripts/bench_recovery.py [--jobs 2] [--seeds 3] [--budget 2000]

Runs one small sweep (problems mixed and HA; optimisers random, cmaes, de) twice in fresh folders with
``--jobs`` local workers: clean, then with the worker running (mixed, random, seed 0) killed by ``os._exit``
(as by the OOM killer). Prints both wall times and their ratio, and checks that exactly that run failed. Run from
the repository root (the workers import this script's crash hook by module name).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one BLAS thread per worker
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import pathlib  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from experiments import config as cfg  # noqa: E402
from experiments import runner  # noqa: E402

_real_execute_run = runner.execute_run


def execute_or_die(run, out_dir):
    """The real run, except that (mixed, random, seed 0) kills its worker process."""
    if (run.problem.name, run.optimizer.name, run.seed_index) == ("mixed", "random", 0):
        os._exit(3)
    return _real_execute_run(run, out_dir)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--budget", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=2, help="alternate clean / crash this many times; best of each")
    args = ap.parse_args()
    base = cfg.config_from_dict({"experiment": {"seeds": args.seeds, "budget": args.budget},
                                 "problems": [{"objective": "mixed"}, {"objective": "HA"}],
                                 "optimizers": [{"name": "random"}, {"name": "cmaes"}, {"name": "de"}]})
    times: dict[str, list[float]] = {"clean": [], "crash": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):  # alternated, so that a change in the machine's load hits both
            for kind in ("clean", "crash"):
                runner.execute_run = execute_or_die if kind == "crash" else _real_execute_run  # workers: by name
                t0 = time.perf_counter()
                res = runner.run_sweep(base.replace(out=str(pathlib.Path(tmp) / f"{kind}-{k}")), jobs=args.jobs,
                                       progress=False)
                times[kind].append(time.perf_counter() - t0)
                assert res.n_failed == (kind == "crash"), res
        runner.execute_run = _real_execute_run
    t_clean, t_crash = min(times["clean"]), min(times["crash"])
    print(f"{res.n_runs} runs, jobs={args.jobs}, budget={args.budget}, best of {args.repeat}: clean {t_clean:.1f} s, "
          f"one killed worker {t_crash:.1f} s, ratio {t_crash / t_clean:.2f}")


if __name__ == "__main__":
    main()
