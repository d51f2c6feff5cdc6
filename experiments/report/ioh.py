"""Export a ``qcar bench`` output folder in the IOHprofiler format that IOHanalyzer reads.

Layout written under ``OUT`` (one folder per optimiser label, one function per problem of the config, the
function id being the problem's 1-based position in the config)::

    OUT/<optimizer>/IOHprofiler_f<id>_<problem>.json              meta data of all runs of that pair
    OUT/<optimizer>/data_f<id>_<problem>/IOHprofiler_f<id>_DIM<d>.dat   their traces

The ``.json`` meta file has the structure IOHexperimenter (the ``ioh`` package's ``logger.Analyzer``,
format version 0.3.3 and later) writes: ``version``, ``suite``, ``function_id``, ``function_name``,
``maximization``, ``algorithm {name, info}``, ``attributes``, ``scenarios [{dimension, path, runs [{instance,
evals, best {evals, y, x}}]}]``; it is written with :func:`json.dumps` (valid JSON: ``ioh`` 0.4.2 itself
writes ``algorithm.info`` unescaped). The ``.dat`` file follows IOHanalyzer's data-format documentation
(https://iohprofiler.github.io/IOHanalyzer/data/, "Raw-data" and "Logging Events"): each run is a block that
starts with the header line ``evaluations raw_y``; its rows are the ones ``ioh``'s own Analyzer logger writes
(its ``ON_IMPROVEMENT`` trigger): the run's first evaluation, every evaluation that improves the best-so-far value,
and the run's last evaluation with its own value (not the best so far), so every run starts at ``evaluations = 1``
(the row by which IOHanalyzer and ``iohinspector`` number runs) and the best-so-far curve of every run is exactly
the running minimum of its ``raw_y`` column.

The value exported (``scale``) is, by default, ``f / f_ref`` (``"ratio"``: 1 at the reference optimum, so
IOHanalyzer's targets are comparable across problems whose raw values span 1e-6 .. 1e1), or the gap
``(f - f_ref) / |f_ref|`` (``"gap"``) or ``f`` itself (``"raw"``); values are written with Python's shortest
round-trip ``repr`` (17 significant digits at most), so nothing is lost (``ioh`` 0.4.2 prints 10 fixed decimals,
which loses SD and TD ~ 1e-5). The export is minimisation (``"maximization": false``); every run of a pair is
instance 1 (the problem is deterministic; runs differ by their seed, recorded in the run files).

Constrained problems (the ride problem): only FEASIBLE evaluations count, as in the report. An infeasible
evaluation's value is written as ``inf`` (it reaches no target; the format's numbers are floats, and ``inf`` is read
as infinity by IOHanalyzer's R reader and by ``iohinspector``'s polars reader), so the rows are the same rule over
the feasible values: evaluation 1 (``inf`` when infeasible), every improvement of the best FEASIBLE value, and the
last evaluation; the running minimum of ``raw_y`` is the trace's best feasible value so far (``History.best``). A
run that never found a feasible design has meta ``best`` ``{"evals": nfev, "y": null, "x": null}`` (strict JSON has
no infinity).
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass

import numpy as np

from qcar_gym.utils.fileio import atomic_write_text

from experiments.config.single import read_saved_config
from experiments.infra.records import read_record, read_trace
from experiments.tracks.single import SUMMARY_COLUMNS, TRACE_KEYS, SingleTrack, load_references, plan_runs

#: Format version written in the meta files (the JSON meta-data format of IOHexperimenter >= 0.3.3).
FORMAT_VERSION = "0.3.3"
SUITE = "qcar-gym"
ATTRIBUTES = ("evaluations", "raw_y")
SCALES = ("ratio", "gap", "raw")


def scaled(f: np.ndarray, f_ref: float, scale: str) -> np.ndarray:
    """The exported value of ``f`` (see the module docstring)."""
    if scale == "ratio":
        if not f_ref > 0:
            raise ValueError(f"scale='ratio' needs f_ref > 0, got f_ref={f_ref!r}; use scale='gap' or 'raw'")
        return np.asarray(f, dtype=float) / f_ref
    if scale == "gap":
        return (np.asarray(f, dtype=float) - f_ref) / (abs(f_ref) if f_ref != 0 else 1.0)
    if scale == "raw":
        return np.asarray(f, dtype=float).copy()
    raise ValueError(f"scale={scale!r}; allowed: {list(SCALES)}")


def improvement_rows(y: np.ndarray) -> np.ndarray:
    """0-based indices of the evaluations written for one run, as ``ioh``'s Analyzer logger picks them: the first
    evaluation, every one that improves the best-so-far value, and the last one."""
    y = np.asarray(y, dtype=float)
    if y.size == 0:
        return np.empty(0, dtype=int)
    best_before = np.concatenate([[np.inf], np.minimum.accumulate(y)[:-1]])
    keep = y < best_before
    keep[0] = keep[-1] = True
    return np.flatnonzero(keep)


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export` wrote: the meta files, and how many runs it exported and skipped (failed/missing)."""

    meta_files: tuple[pathlib.Path, ...]
    runs: int
    skipped: int


def export(run_dir: str | pathlib.Path, out: str | pathlib.Path, *, scale: str = "ratio") -> ExportSummary:
    """Write the finished runs of a ``qcar bench`` folder in the IOHprofiler format (see the module docstring).

    Parameters
    ----------
    run_dir : path
        Output folder of ``qcar bench`` (its ``config.json`` and ``runs/``).
    out : path
        Folder to write into (created).
    scale : str
        ``"ratio"`` (default, ``f / f_ref``), ``"gap"`` or ``"raw"``.
    """
    if scale not in SCALES:
        raise ValueError(f"scale={scale!r}; allowed: {list(SCALES)}")
    run_dir, out = pathlib.Path(run_dir), pathlib.Path(out)
    config = read_saved_config(run_dir)
    load_references(run_dir)
    fids = {p.name: i + 1 for i, p in enumerate(config.problems)}
    groups: dict[tuple[str, str], list] = {}
    skipped = 0
    for run in plan_runs(config):
        json_path, npz_path = SingleTrack.paths(run, run_dir)
        rec = read_record(json_path, SUMMARY_COLUMNS)
        if rec is None or rec.get("fingerprint") != run.fingerprint or rec["row"]["error"] is not None:
            skipped += 1
            continue
        tr = read_trace(npz_path, TRACE_KEYS, optional=("violation",))
        tr.setdefault("violation", np.zeros(tr["f"].shape[0]))
        groups.setdefault((run.optimizer.name, run.problem.name), []).append((run, rec["row"], tr))
    metas = []
    for (opt_name, prob_name), items in groups.items():
        fid = fids[prob_name]
        spec = items[0][0].optimizer
        d = int(items[0][2]["X"].shape[1])
        data_rel = f"data_f{fid}_{prob_name}/IOHprofiler_f{fid}_DIM{d}.dat"
        blocks, runs = [], []
        constrained = items[0][0].problem.constrained
        for run, row, tr in items:
            y = scaled(tr["f"], float(row["f_ref"]), scale)
            if constrained:  # only feasible evaluations count: an infeasible one is written as inf
                y = np.where(tr["violation"] == 0, y, np.inf)
            rows = improvement_rows(y)
            blocks.append(" ".join(ATTRIBUTES) + "\n" + "".join(f"{i + 1} {float(y[i])!r}\n" for i in rows))
            b = int(np.argmin(y))
            best = ({"evals": b + 1, "y": float(y[b]), "x": [float(v) for v in tr["X"][b]]} if np.isfinite(y[b])
                    else {"evals": int(y.size), "y": None, "x": None})  # never feasible
            runs.append({"instance": 1, "evals": int(y.size), "best": best})
        info = json.dumps({"method": spec.method, "options": spec.kwargs, "value": scale,
                           "seeds": [run.seed for run, _, _ in items],
                           **({"feasible_only": True} if constrained else {})}, sort_keys=True)
        meta = {"version": FORMAT_VERSION, "suite": SUITE, "function_id": fid, "function_name": prob_name,
                "maximization": False, "algorithm": {"name": opt_name, "info": info},
                "attributes": list(ATTRIBUTES),
                "scenarios": [{"dimension": d, "path": data_rel, "runs": runs}]}
        folder = out / opt_name
        atomic_write_text(folder / data_rel, "".join(blocks))
        meta_path = folder / f"IOHprofiler_f{fid}_{prob_name}.json"
        atomic_write_text(meta_path, json.dumps(meta, indent=1))
        metas.append(meta_path)
    return ExportSummary(meta_files=tuple(metas), runs=sum(len(v) for v in groups.values()), skipped=skipped)


def read_dat(path: str | pathlib.Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Parse a ``.dat`` raw-data file per IOHanalyzer's documented format: ``(evaluations, raw_y)`` per run.

    A line whose first field is not a number is a run's header (separator); every other line is a complete
    record of the header's columns (space or tab separated); incomplete records raise ``ValueError``.
    """
    runs: list[tuple[list, list]] = []
    header: list[str] | None = None
    for n, line in enumerate(pathlib.Path(path).read_text().splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        try:
            float(fields[0])
        except ValueError:
            header = [h.strip('"') for h in fields]
            if "evaluations" not in header or "raw_y" not in header:
                raise ValueError(f"{path}:{n}: header {header} lacks 'evaluations' or 'raw_y'") from None
            runs.append(([], []))
            continue
        if header is None or len(fields) != len(header):
            raise ValueError(f"{path}:{n}: record {fields} does not match the header {header}")
        runs[-1][0].append(int(fields[header.index("evaluations")]))
        runs[-1][1].append(float(fields[header.index("raw_y")]))
    return [(np.array(e, dtype=int), np.array(y, dtype=float)) for e, y in runs]


def read_export(out: str | pathlib.Path) -> dict[tuple[str, str], dict]:
    """Read an export back: ``{(algorithm, function_name): {"meta": dict, "runs": [(evals, raw_y), ...]}}``."""
    result = {}
    for meta_path in sorted(pathlib.Path(out).glob("*/IOHprofiler_f*.json")):
        meta = json.loads(meta_path.read_text())  # strict JSON
        (scenario,) = meta["scenarios"]
        result[(meta["algorithm"]["name"], meta["function_name"])] = {
            "meta": meta, "runs": read_dat(meta_path.parent / scenario["path"])}
    return result


__all__ = ["ATTRIBUTES", "FORMAT_VERSION", "SCALES", "ExportSummary", "export", "improvement_rows", "read_dat",
           "read_export", "scaled"]
