"""The multi-objective track: every (front, method, seed index) of an MO config, one run each.

A run's record row holds :data:`SUMMARY_COLUMNS`; its trace every evaluation: ``X`` ``(nfev, d)``, ``F`` ``(nfev,
2)`` and ``violation`` ``(nfev,)`` (zeros on an unconstrained front). Seeds come from
:func:`experiments.infra.seeds.run_seed` (front label, method label, index), so adding fronts, methods or seeds
changes no other run. The sweep itself (lock, damage detection and rerun, pool or Dask, signals, progress, the
summary) is the shared one of :mod:`experiments.infra.sweep`.
"""

from __future__ import annotations

import pathlib
import time
import traceback
from dataclasses import dataclass

import numpy as np

from experiments.config.mo import FrontSpec, MethodSpec, MOConfig
from experiments.infra.records import write_run_files
from experiments.infra.seeds import fingerprint, run_seed
from experiments.infra.sweep import RunTrack

SUMMARY_COLUMNS = ("front", "problem", "pair", "method", "seed_index", "seed", "budget", "nfev", "n_front",
                   "wall_s", "message", "error")
TRACE_KEYS = ("X", "F")


@dataclass(frozen=True)
class MORun:
    """One run: a front, a method, a seed index with its derived seed, and the budget."""

    front: FrontSpec
    method: MethodSpec
    seed_index: int
    seed: int
    budget: int

    @property
    def stem(self) -> pathlib.PurePosixPath:
        return pathlib.PurePosixPath(self.front.name, self.method.name, f"seed-{self.seed_index:03d}")

    @property
    def definition(self) -> dict:
        return {"front": self.front.to_dict(), "method": self.method.to_dict(), "seed_index": self.seed_index,
                "seed": self.seed, "budget": self.budget}

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.definition)


def plan_mo_runs(config: MOConfig) -> list[MORun]:
    """Every run, front-major, then method, then seed index."""
    return [MORun(f, m, k, run_seed(config.master_seed, f.name, m.name, k), config.budget)
            for f in config.fronts for m in config.methods for k in range(config.seeds)]


def row_template(run: MORun) -> dict:
    return {"front": run.front.name, "problem": run.front.problem, "pair": ",".join(run.front.pair),
            "method": run.method.name, "seed_index": run.seed_index, "seed": run.seed, "budget": run.budget,
            "nfev": None, "n_front": None, "wall_s": None, "message": None, "error": None}


def execute_mo_run(run: MORun, out_dir) -> dict:
    """Run one MO run and write its files (trace, then record); a failure is recorded, not raised."""
    from optimizers.mo import minimize_mo

    json_path, npz_path = MOTrack.paths(run, pathlib.Path(out_dir))
    row = row_template(run)
    tb = arrays = None
    try:
        prob = run.front.make()
        t0 = time.perf_counter()
        res = minimize_mo(run.method.method, prob.objectives(run.front.pair), prob.bounds, budget=run.budget,
                          seed=run.seed, constraints=prob.constraint_function(), **dict(run.method.options))
        row.update(wall_s=time.perf_counter() - t0, nfev=int(res.nfev), n_front=int(res.F.shape[0]),
                   message=res.message)
        arrays = {"X": res.history.X, "F": res.history.F, "violation": res.history.violation}
    except Exception as exc:  # noqa: BLE001 - a failed run is recorded and the sweep goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
        arrays = None
    write_run_files(json_path, npz_path, {"fingerprint": run.fingerprint, "definition": run.definition,
                                          "row": row, "traceback": tb}, arrays)
    return row


def read_mo_trace(path) -> dict[str, np.ndarray]:
    """A run's evaluations ``X``, ``F``, ``violation`` (zeros for a trace written before it was recorded)."""
    from experiments.infra.records import read_trace

    tr = read_trace(path, TRACE_KEYS, optional=("violation",))
    tr.setdefault("violation", np.zeros(tr["F"].shape[0]))
    return tr


class MOTrack(RunTrack):
    """The multi-objective sweep of an :class:`~experiments.config.mo.MOConfig`."""

    columns = SUMMARY_COLUMNS
    trace_keys = TRACE_KEYS
    optional_keys = ("violation",)
    execute = staticmethod(execute_mo_run)

    def __init__(self, config: MOConfig):
        self.config = config

    def plan(self) -> list[MORun]:
        return plan_mo_runs(self.config)

    def row_template(self, run: MORun) -> dict:
        return row_template(run)

    def cost(self, run: MORun) -> float:
        return float(run.budget)


def run_mo_sweep(config: MOConfig, *, jobs: int = 1, scheduler: str | None = None, progress: bool = True,
                 config_text: str | None = None):
    """Run every unfinished run of an MO config into ``config.out`` (the shared sweep on an :class:`MOTrack`)."""
    from experiments.infra.sweep import run_track

    return run_track(MOTrack(config), config.out, config_data=config.to_dict(), config_text=config_text,
                     jobs=jobs, scheduler=scheduler, progress=progress)


__all__ = ["MORun", "MOTrack", "SUMMARY_COLUMNS", "TRACE_KEYS", "execute_mo_run", "plan_mo_runs", "read_mo_trace",
           "row_template", "run_mo_sweep"]
