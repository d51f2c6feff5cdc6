"""The single-objective sweep: every (problem, optimiser, seed index) of a config, one run each.

A run's record row holds :data:`SUMMARY_COLUMNS`; its trace the arrays ``index`` (1..nfev), ``f``, ``best``
(best-so-far; on a constrained problem the best FEASIBLE value, ``inf`` before the first feasible evaluation),
``X`` ``(nfev, d)`` and ``violation`` (total constraint violation of each evaluation). The reference optima the
runs need are solved once, before the runs, and shared with the workers and the report through
``references.json`` (:func:`share_references`).
"""

from __future__ import annotations

import json
import pathlib
import sys
import time
import traceback
from dataclasses import dataclass

import numpy as np

from qcar_gym.utils.fileio import atomic_write_text

from experiments.config.single import ExperimentConfig, OptimizerSpec, ProblemSpec
from experiments.infra.records import write_run_files
from experiments.infra.seeds import fingerprint, run_seed
from experiments.infra.sweep import RunTrack

#: Columns of ``summary.csv`` in order (``x``: the best design as a JSON list, in the problem's design order).
SUMMARY_COLUMNS: tuple[str, ...] = (
    "problem", "kind", "objective", "optimizer", "method", "seed_index", "seed", "budget", "nfev", "best_f",
    "f_ref", "gap", "feasible", "violation", "x", "wall_s", "error",
)
#: Arrays of a run's trace (``violation`` is optional: traces written before it was saved lack it).
TRACE_KEYS: tuple[str, ...] = ("index", "f", "best", "X")
#: Expected wall time of one run per evaluation relative to the others, by method (others: 1), to weight the
#: progress bar so that its ETA is a time estimate (the ``rl`` method is about 6x slower per evaluation).
EXPECTED_COST: dict[str, float] = {"rl": 6.0}
#: The sweep's shared reference optima (``{fingerprint: {objective: {x, fun, nfev}}}``).
REFERENCES_FILE = "references.json"


@dataclass(frozen=True)
class RunSpec:
    """One run: a problem, an optimiser, a seed index with its derived seed, and the budget."""

    problem: ProblemSpec
    optimizer: OptimizerSpec
    seed_index: int
    seed: int
    budget: int

    @property
    def stem(self) -> pathlib.PurePosixPath:
        """Path of the run's files below ``runs/``, without suffix."""
        return pathlib.PurePosixPath(self.problem.name, self.optimizer.name, f"seed-{self.seed_index:03d}")

    @property
    def definition(self) -> dict:
        """Everything that determines the run's outcome (plain data)."""
        return {"problem": self.problem.to_dict(), "optimizer": self.optimizer.to_dict(),
                "seed_index": self.seed_index, "seed": self.seed, "budget": self.budget}

    @property
    def fingerprint(self) -> str:
        """Hash of :attr:`definition`: a saved result is reused only when it matches."""
        return fingerprint(self.definition)


def plan_runs(config: ExperimentConfig) -> list[RunSpec]:
    """Every run of a config, problem-major, then optimiser, then seed index."""
    return [RunSpec(problem=p, optimizer=o, seed_index=k, seed=run_seed(config.master_seed, p.name, o.name, k),
                    budget=config.budget)
            for p in config.problems for o in config.optimizers for k in range(config.seeds)]


def gap_scale(f_ref: float) -> float:
    """The denominator of the gap ``(f - f_ref) / scale``: ``|f_ref|``, or 1 where the reference value is 0 (the gap
    is then the absolute difference)."""
    return abs(f_ref) if f_ref != 0 else 1.0


def row_template(run: RunSpec) -> dict:
    """The run's summary row before it ran."""
    return {"problem": run.problem.name, "kind": run.problem.problem, "objective": run.problem.objective,
            "optimizer": run.optimizer.name, "method": run.optimizer.method, "seed_index": run.seed_index,
            "seed": run.seed, "budget": run.budget, "nfev": None, "best_f": None, "f_ref": None, "gap": None,
            "feasible": None, "violation": None, "x": None, "wall_s": None, "error": None}


def _check_result(res, budget: int, d: int):
    """The optimiser's history as arrays (``f, best, X, violation``), checked against the contract."""
    f = np.asarray(res.history.f, dtype=float)
    best = np.asarray(res.history.best, dtype=float)
    X = np.asarray(res.history.X, dtype=float)
    violation = np.asarray(res.history.violation, dtype=float)
    nfev = int(res.nfev)
    if nfev > budget:
        raise ValueError(f"optimiser used nfev={nfev} evaluations, more than the budget {budget}")
    if f.shape != (nfev,) or best.shape != (nfev,) or X.shape != (nfev, d) or violation.shape != (nfev,):
        raise ValueError(f"optimiser history shapes f{f.shape}, best{best.shape}, X{X.shape}, "
                         f"violation{violation.shape} do not match nfev={nfev}, d={d}")
    return f, best, X, violation


def execute_run(run: RunSpec, out_dir) -> dict:
    """Run one (problem, optimiser, seed), write its trace and record; never raises on a failing run (the error
    and traceback go into the record). Returns the summary row."""
    import optimizers

    json_path, npz_path = SingleTrack.paths(run, pathlib.Path(out_dir))
    row = row_template(run)
    tb = arrays = None
    try:
        load_references(out_dir)  # solved once by the sweep, not again in every worker
        prob = run.problem.make()
        t0 = time.perf_counter()
        res = optimizers.minimize(run.optimizer.method, prob.objective(run.problem.objective), prob.bounds,
                                  budget=run.budget, seed=run.seed, constraints=prob.constraint_function(),
                                  **run.optimizer.kwargs)
        wall = time.perf_counter() - t0
        f, best, X, violation = _check_result(res, run.budget, prob.bounds.shape[0])
        f_ref = float(prob.reference(run.problem.objective).fun)  # constrained: the best FEASIBLE design
        arrays = {"index": np.arange(1, f.size + 1), "f": f, "best": best, "X": X, "violation": violation}
        feasible = bool(res.feasible)
        # a run that never found a feasible design has no gap (feasible False, gap empty): it reaches no target
        row.update(nfev=int(res.nfev), best_f=float(res.fun), f_ref=f_ref,
                   gap=(float(res.fun) - f_ref) / gap_scale(f_ref) if feasible else None, feasible=feasible,
                   violation=float(res.violation), wall_s=wall, x=[float(v) for v in np.asarray(res.x, dtype=float)])
    except Exception as exc:  # a failing run is recorded, the sweep goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
        arrays = None
    # Outside the try: a file that cannot be written is an I/O error of the sweep (exit 74), not a failed run.
    write_run_files(json_path, npz_path, {"fingerprint": run.fingerprint, "definition": run.definition,
                                          "row": row, "traceback": tb}, arrays)
    return row


def load_references(out_dir) -> None:
    """Make the sweep's shared reference optima (``references.json``) known to this process, if there are any."""
    from qcar_gym.problems.store import import_references

    path = pathlib.Path(out_dir) / REFERENCES_FILE
    data = _read_references(path)
    try:
        import_references(data)
    except (TypeError, KeyError, AttributeError, ValueError) as exc:
        raise ValueError(f"{path} does not hold reference optima ({type(exc).__name__}: {exc}); delete it and "
                         "the next sweep solves them again") from None


def _read_references(path: pathlib.Path) -> dict:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return {}
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} cannot be read as JSON ({exc}); delete it and the next sweep solves the "
                         "reference optima again") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} does not hold reference optima (a JSON object by problem fingerprint), got "
                         f"{type(data).__name__}; delete it and the next sweep solves them again")
    return data


def share_references(runs: list[RunSpec], out_dir: pathlib.Path, progress: bool = True) -> None:
    """Solve the reference optima the runs need once, here, and save them to ``references.json`` for the workers
    and the report: each problem's objective and the objectives its report table shows
    (``Problem.shared_references``). A problem that cannot be built is left to its runs, which record the error; a
    constrained problem without any feasible design raises ``ValueError`` (exit 64) before any run."""
    from qcar_gym.problems.store import NoFeasibleDesign, export_references, known_reference, shipped_reference

    load_references(out_dir)
    path = out_dir / REFERENCES_FILE
    data = _read_references(path)
    for spec in {run.problem.name: run.problem for run in runs}.values():
        try:
            prob = spec.make()
        except Exception:  # noqa: BLE001 - recorded by each of its runs
            continue
        names = list(dict.fromkeys((spec.objective, *prob.shared_references(spec.objective))))
        fp = prob.fingerprint()
        todo = [k for k in names if known_reference(fp, k) is None and shipped_reference(fp, k, prob.design_names)
                is None]
        if progress and todo:
            print(f"qcar bench: solving the reference optima {todo} of problem {spec.name!r} once (not shipped "
                  "with the package)", file=sys.stderr)
        try:
            exported = export_references(prob, names)
        except NoFeasibleDesign as exc:
            raise ValueError(f"problem {spec.name!r} has no feasible design, so no run of it can be scored against "
                             f"a reference ({exc}); change its keywords (a milder road, a larger s_max)") from None
        for k, entry in exported.items():
            data.setdefault(k, {}).update(entry)
    if data:
        atomic_write_text(path, json.dumps(data, indent=1))


class SingleTrack(RunTrack):
    """The single-objective sweep of an :class:`~experiments.config.single.ExperimentConfig`."""

    columns = SUMMARY_COLUMNS
    trace_keys = TRACE_KEYS
    optional_keys = ("violation",)
    execute = staticmethod(execute_run)

    def __init__(self, config: ExperimentConfig):
        self.config = config

    def plan(self) -> list[RunSpec]:
        return plan_runs(self.config)

    def row_template(self, run: RunSpec) -> dict:
        return row_template(run)

    def cost(self, run: RunSpec) -> float:
        return EXPECTED_COST.get(run.optimizer.method, 1.0) * run.budget

    def order(self, runs: list[RunSpec]) -> list[RunSpec]:
        """Seed-major (every problem x optimiser of seed 0, then of seed 1, ...): each stretch of the sweep has the
        same mix of methods, so the weighted bar's ETA stays steady (results do not depend on the order)."""
        return sorted(runs, key=lambda r: r.seed_index)

    def prepare(self, pending: list, out_dir: pathlib.Path, progress: bool) -> None:
        share_references(pending, out_dir, progress=progress)


def run_sweep(config: ExperimentConfig, *, jobs: int = 1, scheduler: str | None = None, progress: bool = True,
              config_text: str | None = None):
    """Run every unfinished run of ``config`` into ``config.out`` and rebuild ``summary.csv``
    (:func:`experiments.infra.sweep.run_track` on a :class:`SingleTrack`); returns the
    :class:`~experiments.infra.sweep.SweepResult`."""
    from experiments.infra.sweep import run_track

    return run_track(SingleTrack(config), config.out, config_data=config.to_dict(), config_text=config_text,
                     jobs=jobs, scheduler=scheduler, progress=progress)


__all__ = ["EXPECTED_COST", "REFERENCES_FILE", "RunSpec", "SUMMARY_COLUMNS", "SingleTrack", "TRACE_KEYS",
           "execute_run", "gap_scale", "load_references", "plan_runs", "row_template", "run_sweep", "share_references"]
