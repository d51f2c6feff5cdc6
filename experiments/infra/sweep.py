"""The sweep every run-based track shares: plan, skip what is finished, rerun what is damaged, run the rest on the
pool (or Dask), keep a progress bar with ETA, and rebuild ``summary.csv`` -- also after an interruption.

A track is a :class:`RunTrack`: its runs (each with a ``stem``, a ``definition`` and its ``fingerprint``), a
module-level function that executes one run and writes its files (never raising on the run's own failure), the
columns of its result rows and the arrays of its traces. Everything else is written once, here.

Layout of an output folder::

    config.toml, config.json, environment.json   the config as given and as resolved, how it ran
    summary.csv                                  one row per run, rebuilt from the run files after every sweep
    runs/<a>/<b>/seed-<k>.json                   the run's record (fingerprint, definition, row, traceback)
    runs/<a>/<b>/seed-<k>.npz                    its trace (the track's arrays)
    .qcar.lock                                   while a sweep runs (:mod:`experiments.infra.lock`)
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import pathlib
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Callable

from qcar_gym.utils.fileio import atomic_write_text

from experiments.infra.dask import iter_dask
from experiments.infra.environment import save_metadata
from experiments.infra.lock import output_lock
from experiments.infra.pool import iter_local
from experiments.infra.progress import progress_bar
from experiments.infra.records import damage, read_record

#: Largest exit status ``qcar bench`` returns (the number of failed runs, capped).
MAX_EXIT_STATUS = 63  # 64 and up are qcar's own error statuses (qcar_gym.utils.exitcodes)


class RunTrack:
    """What a run-based track declares; subclasses set the class attributes and write :meth:`plan` and
    :meth:`row_template`; ``execute`` is a module-level function ``(run, out_dir) -> row``."""

    #: Columns of ``summary.csv`` (every record's row holds them).
    columns: tuple[str, ...] = ()
    #: Arrays every trace holds, and optional ones (older traces may lack them).
    trace_keys: tuple[str, ...] = ()
    optional_keys: tuple[str, ...] = ()
    #: The command named in messages.
    what: str = "qcar bench"
    execute: Callable = staticmethod(lambda run, out_dir: {})

    def plan(self) -> list:
        """Every run, in the order of the files and the summary."""
        raise NotImplementedError

    def row_template(self, run) -> dict:
        """A result row with the run's own fields filled and every other column ``None``."""
        raise NotImplementedError

    def cost(self, run) -> float:
        """Expected relative time of a run (weights the progress bar; 1 by default)."""
        return 1.0

    def order(self, runs: list) -> list:
        """The order the pending runs are executed in (default: as planned)."""
        return runs

    def prepare(self, pending: list, out_dir: pathlib.Path, progress: bool) -> None:
        """Work done once before the runs (e.g. solving the references they share)."""

    # -- written once for every track ----------------------------------------------------------------------------
    @staticmethod
    def paths(run, out_dir: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
        """The run's record (``.json``) and trace (``.npz``) paths in ``out_dir``."""
        base = pathlib.Path(out_dir) / "runs" / run.stem
        return base.with_suffix(".json"), base.with_suffix(".npz")

    def damage(self, run, out_dir: pathlib.Path) -> str | None:
        """Why the run's files cannot be used, or ``None`` (fine, absent, failed or of another definition)."""
        json_path, npz_path = self.paths(run, out_dir)
        return damage(json_path, npz_path, run.fingerprint, self.columns, self.trace_keys,
                      optional=self.optional_keys)

    def is_finished(self, run, out_dir: pathlib.Path) -> bool:
        """Whether the run has a successful record of its definition and a readable trace."""
        if self.damage(run, out_dir) is not None:
            return False
        rec = read_record(self.paths(run, out_dir)[0], self.columns)
        return rec is not None and rec["fingerprint"] == run.fingerprint and rec["row"].get("error") is None \
            and self.paths(run, out_dir)[1].is_file()

    def failure_row(self, run, out_dir: pathlib.Path, exc: BaseException, tb: str | None = None) -> dict:
        """Record a run whose worker died or raised (the run function itself never raises)."""
        row = self.row_template(run)
        row["error"] = f"{type(exc).__name__}: {exc}"
        tb = tb if tb is not None else "".join(traceback.format_exception(exc))
        record = {"fingerprint": run.fingerprint, "definition": run.definition, "row": row, "traceback": tb}
        atomic_write_text(self.paths(run, out_dir)[0], json.dumps(record, indent=1))
        return row

    def collect_rows(self, out_dir: pathlib.Path) -> list[dict]:
        """Rows of the planned runs that have a readable record of their definition, in plan order (a damaged one
        is left out, like a missing one: the sweep reruns it)."""
        rows = []
        for run in self.plan():
            try:
                rec = read_record(self.paths(run, out_dir)[0], self.columns)
            except ValueError:
                continue
            if rec is not None and rec["fingerprint"] == run.fingerprint:
                rows.append(rec["row"])
        return rows

    def write_summary(self, out_dir: pathlib.Path) -> pathlib.Path:
        """Rebuild ``summary.csv`` from the run files (atomically)."""
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        for row in self.collect_rows(out_dir):
            w.writerow({k: ("" if row.get(k) is None else (repr(row[k]) if isinstance(row[k], float) else row[k]))
                        for k in self.columns})
        path = pathlib.Path(out_dir) / "summary.csv"
        atomic_write_text(path, buf.getvalue())
        return path


@dataclass(frozen=True)
class SweepResult:
    """Outcome of :func:`run_track`: ``out_dir``; runs in the plan, skipped as finished, run now, failed in the
    final summary; wall time of this invocation [s]."""

    out_dir: pathlib.Path
    n_runs: int
    n_skipped: int
    n_ran: int
    n_failed: int
    wall_s: float

    @property
    def exit_status(self) -> int:
        """``min(n_failed, 63)``: 0 when every run succeeded."""
        return min(self.n_failed, MAX_EXIT_STATUS)


def check_jobs(jobs, scheduler) -> None:
    """``ValueError`` unless ``jobs`` is a positive int and ``scheduler`` ``None`` or a non-empty string."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler):
        raise ValueError(f"scheduler must be an address string such as 'tcp://HOST:PORT', got {scheduler!r}")


def run_track(track: RunTrack, out_dir, *, config_data: dict, config_text: str | None = None, jobs: int = 1,
              scheduler: str | None = None, progress: bool = True, locked: bool = False) -> SweepResult:
    """Run every unfinished run of ``track`` into ``out_dir`` and rebuild ``summary.csv``.

    ``jobs`` local worker processes ("spawn": a script calling this with ``jobs > 1`` needs the ``if __name__ ==
    "__main__":`` guard; 1 runs in this process), or a Dask ``scheduler`` address. ``locked``: the caller holds
    the folder's lock already. Raises ``OutputLocked`` (another live job holds the folder), ``ClusterUnavailable``,
    ``OSError`` (a local file or folder; ``filename`` names it), ``ValueError`` (bad arguments) and
    ``KeyboardInterrupt`` (queued runs dropped, running ones ended; ``summary.csv`` lists the finished runs).
    """
    check_jobs(jobs, scheduler)
    t0 = time.perf_counter()
    out_dir = pathlib.Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "the output folder (--out) is an existing file", str(out_dir))
    with output_lock(out_dir, track.what) if not locked else contextlib.nullcontext():
        save_metadata(config_data, out_dir, config_text)
        runs = track.plan()
        pending = []
        for r in runs:
            why = track.damage(r, out_dir)
            if why is not None:
                print(f"{track.what}: {why}: running it again", file=sys.stderr)
            if why is not None or not track.is_finished(r, out_dir):
                pending.append(r)
        track.prepare(pending, out_dir, progress)
        pending = track.order(pending)
        n_failed_now, done = 0, len(runs) - len(pending)
        total = sum(track.cost(r) for r in runs)
        with progress_bar(total, initial=total - sum(track.cost(r) for r in pending), desc=track.what,
                          disable=not progress) as bar:
            bar.set_postfix_str(f"runs {done}/{len(runs)}, failed=0", refresh=False)
            it = (iter_dask(pending, out_dir, scheduler, track.execute, track.failure_row) if scheduler
                  else iter_local(pending, out_dir, jobs, track.execute, track.failure_row))
            try:
                for run, row in it:
                    n_failed_now += row.get("error") is not None
                    done += 1
                    bar.set_postfix_str(f"runs {done}/{len(runs)}, failed={n_failed_now}", refresh=False)
                    bar.update(track.cost(run))
            finally:  # also after Ctrl-C / SIGTERM: stop the workers, then list the runs finished so far
                it.close()
                track.write_summary(out_dir)
        n_failed = sum(1 for r in track.collect_rows(out_dir) if r.get("error") is not None)
    return SweepResult(out_dir=out_dir, n_runs=len(runs), n_skipped=len(runs) - len(pending), n_ran=len(pending),
                       n_failed=n_failed, wall_s=time.perf_counter() - t0)


__all__ = ["MAX_EXIT_STATUS", "RunTrack", "SweepResult", "check_jobs", "run_track"]
