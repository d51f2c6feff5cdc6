"""The dataset build (``qcar dataset``): a problem's reference optimum at every condition of a sampling, on the
shared run infrastructure -- the folder lock, rows kept as they finish and checked when resumed, the worker pool
(``jobs``), progress with ETA; the tables and the card are written once every row is there.

Files in the output folder: ``spec.json`` (what is being built), ``rows.jsonl`` (one finished row per line, as
it finished: a line that is cut, not JSON, of another index or condition, or missing columns is solved again),
``dataset.csv`` (and ``dataset.parquet`` with the ``data`` extra) and ``card.json`` (:mod:`qcar_gym.problems.datasets`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pathlib
import platform
import sys
import time
import traceback
from typing import Any, Callable

from qcar_gym.problems.datasets import SOLVER_ACCURACY, Sampling, row_terms, solve_row
from qcar_gym.problems.penalty import PENALTY_GRID, penalty_rule, penalty_terms, pool
from qcar_gym.problems.registry import condition_space, make_problem
from qcar_gym.utils.fileio import atomic_write_bytes, atomic_write_text

from experiments.infra.lock import output_lock
from experiments.infra.pool import iter_local
from experiments.infra.progress import progress_bar

#: Columns every finished row holds (besides its conditions and its problem's design, metrics, constraints).
ROW_KEYS = ("feasible", "objective", "nfev", "fingerprint")
#: Most conditions one dataset may have (each is a reference solve).
MAX_CONDITIONS = 1_000_000


class DatasetIncomplete(RuntimeError):
    """Some conditions' solves failed: ``failures`` ``[(condition, error, traceback), ...]``; every other row is kept
    in ``rows.jsonl``, and the same build does the failed ones again."""

    def __init__(self, failures: list[tuple[dict, str, str]], rows_path: pathlib.Path):
        self.failures = failures
        first = failures[0]
        super().__init__(f"{len(failures)} condition(s) failed, e.g. {first[0]}: {first[1]} (the finished rows are "
                         f"kept in {rows_path}: rerun the same command to do the failed ones again)")


def solve_item(item: tuple, out_dir=None) -> dict:
    """``{"index", "row"}`` of one condition (a pool item ``(index, problem, objective, condition, kwargs)``), or
    ``{"index", "error", "traceback"}`` when it fails."""
    i, problem, objective, condition, kwargs = item
    try:
        return {"index": i, "row": solve_row(problem, objective, condition, kwargs)}
    except Exception as exc:  # noqa: BLE001 - reported by the build, which stops with it
        return {"index": i, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def _item_failure(item: tuple, out_dir, exc: BaseException, tb: str | None) -> dict:
    return {"index": item[0], "error": f"{type(exc).__name__}: {exc}",
            "traceback": tb or "".join(traceback.format_exception(exc))}


def read_rows(path: pathlib.Path, want: list[dict], names, *, warn=print) -> dict[int, dict]:
    """The usable rows of ``rows.jsonl`` by index: a JSON object ``{"index": i, "row": {...}}`` with ``0 <= i <
    len(want)``, a row at condition ``want[i]`` holding :data:`ROW_KEYS`; every other line is reported through
    ``warn`` and left to be solved again (the last usable line of an index wins)."""
    done: dict[int, dict] = {}
    if not path.exists():
        return done
    for k, line in enumerate(path.read_text().splitlines(), start=1):
        why = None
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            why = "not JSON (a line cut by an interruption?)"
        else:
            i = entry.get("index") if isinstance(entry, dict) else None
            row = entry.get("row") if isinstance(entry, dict) else None
            if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(want) or not isinstance(row, dict):
                why = "not an {index, row} object of this dataset"
            elif any(row.get(c) != want[i][c] for c in names):
                why = f"row {i} is at condition {[row.get(c) for c in names]}, expected {list(want[i].values())}"
            elif any(c not in row for c in ROW_KEYS):
                why = f"row {i} lacks {[c for c in ROW_KEYS if c not in row]}"
        if why is not None:
            warn(f"qcar dataset: {path} line {k}: {why}: solving that condition again")
            continue
        done[i] = row
    return done


def build_dataset(problem: str, out, *, objective: str | None = None, sampling: Sampling = Sampling(),
                  problem_kwargs: dict | None = None, progress: bool = True, jobs: int = 1,
                  on_row: Callable[[int, dict], None] | None = None) -> pathlib.Path:
    """Solve the reference optimum at every condition of ``sampling`` and write the dataset into ``out``.

    Parameters
    ----------
    problem : str
        A registered problem with a condition space (``"paper"``, ``"ride"``, ...).
    out : path
        Output folder (created, locked while the build runs). Holding the unfinished rows of the SAME dataset,
        the build resumes; holding another dataset, ``ValueError``.
    objective : str, optional
        Objective whose optimum is solved (default: the problem's default).
    sampling : Sampling
        Seeded uniform sample or grid of the condition space.
    problem_kwargs : dict, optional
        The problem's other keywords (e.g. ``{"s_max": 0.05}``); may not name a condition.
    progress : bool
        A progress bar with ETA on stderr.
    jobs : int
        Worker processes solving conditions (1: in this process); the rows are the same for any ``jobs``.
    on_row : callable, optional
        ``on_row(index, row)`` after each row is kept.

    Returns
    -------
    pathlib.Path
        The folder.

    Raises
    ------
    OutputLocked
        When another build holds the folder.
    DatasetIncomplete
        Naming the conditions whose solve failed (the other rows are kept).
    KeyboardInterrupt
        Ctrl-C (the rows are kept).
    """
    space = condition_space(problem)
    problem_kwargs = dict(problem_kwargs or {})
    both = sorted(set(problem_kwargs) & set(space.names))
    if both:
        raise ValueError(f"problem_kwargs may not set conditions {both}: they come from the sampling")
    base = make_problem(problem, **problem_kwargs)
    objective = base.canonical(objective)
    conds = sampling.conditions(space)
    n = len(next(iter(conds.values())))
    if n > MAX_CONDITIONS:
        raise ValueError(f"the sampling gives {n} conditions, more than {MAX_CONDITIONS} (each is a reference solve)")
    want = [space.row(conds, i) for i in range(n)]
    out = pathlib.Path(out)
    spec = {"problem": problem, "objective": objective, "problem_kwargs": problem_kwargs,
            "sampling": sampling.to_dict(), "rows": n}
    with output_lock(out, "qcar dataset"):
        spec_path, rows_path = out / "spec.json", out / "rows.jsonl"
        if spec_path.exists():
            old = json.loads(spec_path.read_text())
            if old != json.loads(json.dumps(spec)):
                raise ValueError(f"{out} holds another dataset ({old}); pick another --out or empty it")
        else:
            atomic_write_text(spec_path, json.dumps(spec, indent=1) + "\n")
        done = read_rows(rows_path, want, space.names, warn=lambda m: print(m, file=sys.stderr))
        t0, c0 = time.perf_counter(), time.process_time()
        todo = [(i, problem, objective, want[i], problem_kwargs) for i in range(n) if i not in done]
        failures = []
        with open(rows_path, "a") as fh, progress_bar(n, initial=n - len(todo), desc=f"dataset {problem}/{objective}",
                                                      disable=not progress, unit="cond") as bar:
            it = iter_local(todo, out, jobs, solve_item, _item_failure)
            try:
                for _, res in it:
                    if "error" in res:
                        failures.append((want[res["index"]], res["error"], res.get("traceback", "")))
                        continue
                    fh.write(json.dumps({"index": res["index"], "row": res["row"]}) + "\n")
                    fh.flush()
                    os.fsync(fh.fileno())
                    done[res["index"]] = res["row"]
                    if on_row is not None:
                        on_row(res["index"], res["row"])
                    bar.update(1)
            finally:
                it.close()
        if failures:
            raise DatasetIncomplete(failures, rows_path)
        rows = [done[i] for i in range(n)]
        # every row is there: the rows file again holds exactly one usable line per condition, in order
        atomic_write_text(rows_path, "".join(json.dumps({"index": i, "row": r}) + "\n" for i, r in enumerate(rows)))
        _add_penalty_terms(base, objective, rows, want)
        _write_tables(out, list(rows[0]), rows)
        _write_card(out, spec, base, space, rows, len(todo), time.perf_counter() - t0, time.process_time() - c0)
    return out


def _add_penalty_terms(base, objective: str, rows: list[dict], want: list[dict]) -> None:
    """Rows resumed from a build before the penalty rule was shared lack its terms: add them."""
    if not base.constraint_names:
        return
    for row, condition in zip(rows, want):
        if "penalty_f_min" not in row:
            t = penalty_terms(base.with_conditions(**condition), objective,
                              float(row["objective"]) if row["feasible"] else None)
            row.update(penalty_f_min=t.f_min, penalty_f_max=t.f_max, penalty_v_max=t.v_max)


def _write_card(out: pathlib.Path, spec: dict, base, space, rows: list[dict], solved: int, wall: float,
                cpu: float) -> None:
    from qcar_gym import __version__

    columns = list(rows[0])
    units = {**dict(zip(space.names, space.units)), **dict(zip(base.design_names, base.design_units)), **base.units}
    card = {
        **spec,
        "package": "qcar-gym", "package_version": __version__, "python": platform.python_version(),
        "conditions": space.to_dict()["conditions"],
        "solver": {**base.solver_card(), "accuracy": SOLVER_ACCURACY + (
            "; the best FEASIBLE design (where none is: feasible=false)" if base.constraint_names else "")},
        "columns": {c: units.get(c, "") for c in columns},
        "feasible_rows": int(sum(bool(r["feasible"]) for r in rows)),
        "nfev_total": int(sum(int(r["nfev"]) for r in rows)),
        **({"penalty_bound_max": max((float(r["penalty_bound"]) for r in rows if r["feasible"]), default=0.0),
            "penalty_grid": PENALTY_GRID, "penalty_rule": penalty_rule(),
            "penalty": pool(row_terms(r) for r in rows).weight} if base.constraint_names else {}),
        "time_this_call_s": {"wall": round(wall, 3), "cpu": round(cpu, 3)},
        "rows_solved_this_call": solved,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "files": ["dataset.csv"] + (["dataset.parquet"] if (out / "dataset.parquet").exists() else []),
    }
    atomic_write_text(out / "card.json", json.dumps(card, indent=1) + "\n")


def _write_tables(out: pathlib.Path, columns: list[str], rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c, math.nan)) for c in columns])
    atomic_write_text(out / "dataset.csv", buf.getvalue())
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        (out / "dataset.parquet").unlink(missing_ok=True)  # never leave a stale one beside a new CSV
        return
    table = pa.table({c: [r.get(c, math.nan) for r in rows] for c in columns})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    atomic_write_bytes(out / "dataset.parquet", sink.getvalue().to_pybytes())


def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


__all__ = ["DatasetIncomplete", "MAX_CONDITIONS", "ROW_KEYS", "build_dataset", "read_rows", "solve_item"]
