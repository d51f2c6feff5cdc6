"""Time of the reference solver (version 3), one core.

    python experiments/scripts/bench_reference.py [--quick] [--constrained-only]
    python experiments/scripts/bench_reference.py --dataset

For each condition it solves the ideal point (HA, CF, SD, TD) and, on the step, the ``J_mixed`` optimum, and
prints CPU seconds (``time.process_time``, one thread) and the optimum values, then the median time over the step
conditions. Conditions: the step road at nine driver masses from 50 to 110 kg, the bump, and the ISO 8608 C road
at 20 m/s (seed 1). (Solver version 1, ``method="legacy"``, is gone; cold solves against another checkout of the
code, in fresh processes, are in ``bench_speed.py --base``.)

Then the constrained solver (version 2: a 9^4 grid) on the ride problem's ``AW_seat`` at four conditions and on
the robust problem's default, each against version 1's 11^4 grid in the same run (``grid=11``; the feasibility
margin is in both), with the optima's relative difference. ``--constrained-only`` runs just that part.

``--dataset`` instead solves the shipped ride dataset's 150 conditions again (``qcar_gym.problems.datasets.solve_row``, its
shipped rows switched off so that the solver runs) with the ride problem's kept grids and without them
(``qcar_gym.problems.ride.problem.CACHED_GRIDS`` emptied), CPU seconds in the same run, and the rows' largest difference.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, set before numpy loads
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import qcar_gym  # noqa: E402
from qcar_gym.metrics.definitions import MIXED_TERMS  # noqa: E402


def solve_new(prob, mixed: bool):
    """Version 3 through the problem: one grid, the four terms polished together, then J_mixed (same call)."""
    fresh = qcar_gym.Problem(prob.params, prob.road)  # no grid or optimum held from an earlier call
    return fresh.solve_references(list(MIXED_TERMS) + (["mixed"] if mixed else []))


def timed(fn, *args):
    t0 = time.process_time()
    out = fn(*args)
    return out, time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="step at m = 80 only")
    ap.add_argument("--constrained-only", action="store_true", help="only the constrained (ride, robust) part")
    ap.add_argument("--dataset", action="store_true",
                    help="only the shipped ride dataset solved again, with and without the kept grids")
    args = ap.parse_args()
    if args.dataset:
        dataset_rebuild()
        return
    if not args.constrained_only:
        unconstrained(args)
    constrained()


def constrained() -> None:
    """Constrained solver version 2 (9^4 grid) against version 1's 11^4 grid, CPU seconds in the same run: each ride
    condition cold (no grid kept in the process) and warm (the same driver mass solved before at another road: the
    ride problem keeps the grid's unit-density variances per parameter set, so only the polish is left)."""
    from qcar_gym.problems.ride.problem import clear_grid_cache

    # (label, problem, conditions, objective, other road for the warm timing: the same mass on another road
    # reuses the kept grid of that mass)
    cases = [("ride m=65 C 25 m/s", "ride", dict(), "AW_seat", dict(road_class="A", speed=10.0)),
             ("ride m=95 B 15 m/s", "ride", dict(m=95.0, road_class="B", speed=15.0), "AW_seat",
              dict(road_class="A", speed=10.0)),
             ("ride m=50 A 35 m/s", "ride", dict(m=50.0, road_class="A", speed=35.0), "AW_seat",
              dict(road_class="B", speed=10.0)),
             ("ride m=110 C 10 m/s", "ride", dict(m=110.0, road_class="C", speed=10.0), "AW_seat",
              dict(road_class="A", speed=10.0)),
             ("robust (21 masses)", "robust", dict(), "AW_seat_mean", None)]
    qcar_gym.make_problem("ride").solve_reference("AW_seat")  # imports and first-call costs out of the timings
    print(f"\n{'constrained':22} {'v2 cold':>8} {'v2 warm':>8} {'11^4':>8} {'speed-up':>8}  v2 optimum (v2/11^4 - 1)"
          "\n(CPU s; warm: the same mass solved before on another road)")
    cold, warm = [], []
    for label, name, kw, key, other_road in cases:
        prob = qcar_gym.make_problem(name, **kw)
        clear_grid_cache()
        new, t_new = timed(prob.solve_reference, key)
        t_warm = float("nan")
        if other_road is not None:
            other = prob.with_conditions(**other_road)
            clear_grid_cache()
            other.solve_reference(key)  # keeps this mass's grid
            again, t_warm = timed(prob.solve_reference, key)
            assert again.fun == new.fun, (again.fun, new.fun)
            cold.append(t_new)
            warm.append(t_warm)
        old, t_old = timed(lambda: prob.solve_reference(key, grid=11))
        rel = new.fun / old.fun - 1
        print(f"{label:22} {t_new:8.2f} {t_warm:8.2f} {t_old:8.2f} {t_old / t_new:8.1f}  {new.fun:.10g} ({rel:+.1e})",
              flush=True)
    print(f"ride: {min(cold):.2f}-{max(cold):.2f} CPU s per condition cold, {min(warm):.2f}-{max(warm):.2f} warm "
          "(version 2)")


def dataset_rebuild() -> None:
    """The shipped ride dataset's conditions solved again, with the kept grids and without, in the same run."""
    import qcar_gym.problems.conditions as conditions
    import qcar_gym.problems.paper.problem as problem_module
    import qcar_gym.problems.ride.problem as ride
    from qcar_gym.problems.datasets import shipped_dataset, solve_row

    d = shipped_dataset("ride")
    conds = [{k: d.columns[k][i].item() for k in ("m", "speed", "road_class")} for i in range(len(d))]
    conditions._shipped_reference = lambda prob, key: None  # solve: do not read the shipped rows
    kept = ride.CACHED_GRIDS
    solve_row("ride", "AW_seat", conds[0])  # imports and first-call costs out of the timings
    results = {}
    for label, grids in (("kept grids", kept), ("no kept grid", ())):
        ride.CACHED_GRIDS = grids
        ride.clear_grid_cache()
        problem_module._SOLVED.clear()
        rows, t = timed(lambda: [solve_row("ride", "AW_seat", c) for c in conds])
        results[label] = rows
        print(f"{label:13} {len(rows)} conditions ({sum(r['feasible'] for r in rows)} feasible): {t:6.2f} CPU s",
              flush=True)
    ride.CACHED_GRIDS = kept
    a, b = results["kept grids"], results["no kept grid"]
    diff = max((abs(x["objective"] / y["objective"] - 1) for x, y in zip(a, b) if x["feasible"]), default=0.0)
    assert [x["feasible"] for x in a] == [y["feasible"] for y in b]
    print(f"largest relative difference of the optima, kept grids vs none: {diff:.1e}")


def unconstrained(args) -> None:
    masses = (80,) if args.quick else (50, 57.5, 65, 72.5, 80, 87.5, 95, 102.5, 110)
    conditions = [(f"step m={m:g}", dict(m=float(m)), True) for m in masses]
    if not args.quick:
        conditions += [("bump", dict(road="bump"), False),
                       ("ISO C 20 m/s seed 1", dict(road="iso8608", road_kwargs={"road_class": "C", "speed": 20,
                                                                                  "seed": 1}), False)]
    print(f"{'condition':22} {'v3 CPU s':>9}  objective: v3 value")
    step_times = []
    for label, kw, mixed in conditions:
        prob = qcar_gym.make_problem("paper", **kw)
        new, t_new = timed(solve_new, prob, mixed)
        cells = [f"{k}: {r.fun:.10g}" for k, r in new.items()]
        print(f"{label:22} {t_new:9.2f}  " + "; ".join(cells), flush=True)
        if mixed:
            step_times.append(t_new)
    print(f"median over the {len(step_times)} step conditions (ideal point + J_mixed): "
          f"{float(np.median(step_times)):.2f} CPU s")


if __name__ == "__main__":
    main()
