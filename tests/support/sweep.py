"""Reading a single-objective sweep's output folder in tests: its plan, run files, traces and summary (thin
helpers over :mod:`experiments.tracks.single` and :mod:`experiments.infra.records`)."""

from __future__ import annotations

import csv
import pathlib

import numpy as np

from experiments.infra.lock import LOCK_FILE, output_lock  # noqa: F401 - re-exported for the fault tests
from experiments.infra.records import read_record
from experiments.infra.records import read_trace as _read
from experiments.infra.sweep import MAX_EXIT_STATUS, SweepResult  # noqa: F401
from experiments.tracks.single import (EXPECTED_COST, REFERENCES_FILE, SUMMARY_COLUMNS, TRACE_KEYS,  # noqa: F401
                                       SingleTrack, execute_run, plan_runs, run_sweep)


def run_paths(run, out: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """The run's record and trace paths."""
    return SingleTrack.paths(run, pathlib.Path(out))


def read_trace(path, nfev: int | None = None) -> dict[str, np.ndarray]:
    """A run's trace (``violation`` zeros where an old trace lacks it)."""
    tr = _read(path, TRACE_KEYS, nfev=nfev, optional=("violation",))
    tr.setdefault("violation", np.zeros(tr["f"].shape[0]))
    return tr


def read_result(path) -> dict | None:
    """A run's record (``None`` when absent; ``ValueError`` naming the file when damaged)."""
    return read_record(path, SUMMARY_COLUMNS)


def is_finished(run, out) -> bool:
    """Whether a run has a successful record of its definition and a readable trace."""
    return SingleTrack(None).is_finished(run, pathlib.Path(out))


def read_summary(path) -> list[dict[str, str]]:
    """Rows of a ``summary.csv`` as dicts of strings."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def design(row: dict) -> np.ndarray:
    """The best design of a summary row (its ``x`` column, a JSON list)."""
    import json

    x = row["x"]
    return np.array(json.loads(x) if isinstance(x, str) else x, dtype=float)
