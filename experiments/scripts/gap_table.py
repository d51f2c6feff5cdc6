"""Median relative gap to the reference optimum of J_mixed, per optimiser and budget.

    python experiments/scripts/gap_table.py [--budgets 100 500 2000] [--seeds 5] [--methods ga cmaes de rl random]

For every method (default: all registered) and budget, runs ``optimizers.minimize`` on the paper preset's
``J_mixed`` (step road) for seeds ``0 .. seeds-1``, each run at exactly that budget with default options, and
prints a Markdown table of the median gap ``(f - f_ref) / f_ref`` to ``prob.reference("mixed").fun``, with
the [min, max] over seeds and the median wall time per run.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, set before numpy loads
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import optimizers  # noqa: E402
import qcar_gym  # noqa: E402


def gaps(method: str, budget: int, seeds: range) -> tuple[np.ndarray, np.ndarray]:
    """Relative gaps and wall times [s] of ``method`` at ``budget`` for each seed."""
    prob = qcar_gym.make_problem("paper")
    f, ref = prob.objective("mixed"), prob.reference("mixed").fun
    out, wall = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        res = optimizers.minimize(method, f, prob.bounds, budget=budget, seed=seed)
        wall.append(time.perf_counter() - t0)
        if res.nfev > budget:
            raise RuntimeError(f"{method} spent {res.nfev} > {budget} evaluations")
        out.append((res.fun - ref) / ref)
    return np.array(out), np.array(wall)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", type=int, nargs="+", default=[100, 500, 2000])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--methods", nargs="+", default=list(optimizers.available()))
    args = ap.parse_args(argv)
    seeds = range(args.seeds)
    header = "| method | " + " | ".join(f"gap @ {b} (min..max) | s/run @ {b}" for b in args.budgets) + " |"
    print(f"J_mixed, paper preset, step road; f_ref = {qcar_gym.make_problem('paper').reference('mixed').fun:.11g};"
          f" median over seeds 0..{args.seeds - 1}; default options\n")
    print(header)
    print("|" + "---|" * (1 + 2 * len(args.budgets)))
    for method in args.methods:
        cells = []
        for b in args.budgets:
            g, w = gaps(method, b, seeds)
            cells.append(f"{np.median(g):.3g} ({g.min():.2g}..{g.max():.2g}) | {np.median(w):.3g}")
        print(f"| {method} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
