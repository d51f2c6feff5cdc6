"""Run a benchmark sweep: every (problem, optimiser, seed index) of a config, each run in its own files.

Layout of an output folder::

    config.toml            the config text as given
    config.json            the resolved config (after command-line overrides); the report reads it
    environment.json       package versions, Python, machine, command line, time
    summary.csv            one row per run, rebuilt from the per-run files after every sweep
    runs/<problem>/<optimizer>/seed-<k>.json   the run's result row (+ traceback if it failed)
    runs/<problem>/<optimizer>/seed-<k>.npz    its trace: index, f, best (best-so-far), X (designs), violation

    .qcar-bench.lock       while a sweep runs: {"pid", "host"} of the process that holds the folder

Each file is written atomically (temporary file + ``os.replace``) and the ``.json`` last. A run counts as
finished when its ``.json`` is a readable run record with the same definition (problem, optimiser and options,
budget, seed) and no error, and its ``.npz`` trace loads with the arrays ``index, f, best, X`` of ``nfev``
rows. Rerunning a sweep skips finished runs; failed runs, runs whose definition changed and runs with damaged or
missing files are run again.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import functools
import hashlib
import io
import json
import multiprocessing
import multiprocessing.connection
import os
import pathlib
import platform
import socket
import sys
import threading
import time
import traceback
import zipfile
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata

import numpy as np

from qcar_gym.utils.fileio import atomic_write_bytes, atomic_write_text

from .config import ExperimentConfig, OptimizerSpec, ProblemSpec

#: Columns of ``summary.csv`` in order.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "problem", "objective", "road", "optimizer", "method", "seed_index", "seed", "budget", "nfev", "best_f",
    "f_ref", "gap", "feasible", "violation", "k_c", "c_c", "k_s", "c_s", "wall_s", "error",
)
#: Largest exit status ``qcar bench`` returns (the number of failed runs, capped).
MAX_EXIT_STATUS = 63  # 64 and up are qcar's own error statuses (qcar_gym.cli)
#: Lock file of a running sweep in its output folder.
LOCK_FILE = ".qcar-bench.lock"
#: Arrays of a run's trace.
TRACE_KEYS: tuple[str, ...] = ("index", "f", "best", "X")
#: Expected wall time of one run per evaluation relative to the others, by method (others: 1). Used only to
#: weight the progress bar, so that its ETA is a time estimate and not a count of runs. From the committed
#: default sweep (docs/bench/report.md, wall time per method): 130 s for the 75 ``rl`` runs against 12-25 s
#: (mean 20 s) for each other method's 75 runs of the same budget, i.e. 6.5x.
EXPECTED_COST: dict[str, float] = {"rl": 6.0}
#: Seconds between the "no workers yet" notices while a Dask scheduler has no workers.
NO_WORKER_NOTICE_S = 30.0
#: Seconds between a pool worker's checks that the sweep's process is still alive.
PARENT_POLL_S = 0.5


class ClusterUnavailable(RuntimeError):
    """The Dask scheduler cannot be reached, was lost mid-sweep, or the ``[dask]`` extra is missing."""


class OutputLocked(RuntimeError):
    """Another live sweep holds the output folder's lock."""


_VERSIONED = ("qcar-gym", "numpy", "scipy", "gymnasium", "stable-baselines3", "cma", "torch", "dask",
              "distributed", "tqdm", "matplotlib")


def _stable_int(text: str) -> int:
    """A 32-bit integer from a label, the same on every machine and Python (unlike ``hash``)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def run_seed(master_seed: int, problem: str, optimizer: str, index: int) -> int:
    """Seed of one run: ``SeedSequence(master_seed, spawn_key=(h(problem), h(optimizer), index))``.

    The key holds the run's own labels, so adding or removing problems, optimisers or seeds does not change any
    other run's seed. Returns a non-negative integer below ``2**63`` (what the optimiser gets and the files save).
    """
    ss = np.random.SeedSequence(master_seed, spawn_key=(_stable_int(problem), _stable_int(optimizer), int(index)))
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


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
        return hashlib.sha256(json.dumps(self.definition, sort_keys=True).encode()).hexdigest()[:16]


def plan_runs(config: ExperimentConfig) -> list[RunSpec]:
    """Every run of a config, problem-major, then optimiser, then seed index."""
    return [
        RunSpec(problem=p, optimizer=o, seed_index=k, seed=run_seed(config.master_seed, p.name, o.name, k),
                budget=config.budget)
        for p in config.problems for o in config.optimizers for k in range(config.seeds)
    ]


# Files ----------------------------------------------------------------------------------------------------------
def run_paths(run: RunSpec, out_dir: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """The run's result (``.json``) and trace (``.npz``) paths in ``out_dir``."""
    base = out_dir / "runs" / run.stem
    return base.with_suffix(".json"), base.with_suffix(".npz")


def read_trace(path: str | pathlib.Path, nfev: int | None = None) -> dict[str, np.ndarray]:
    """A run's trace: ``index`` (1..nfev), ``f``, ``best`` (best-so-far; on a constrained problem the best
    FEASIBLE value, ``inf`` before the first feasible evaluation), ``X`` ``(nfev, 4)`` and ``violation`` (total
    constraint violation of each evaluation; zeros for a trace written before it was saved).

    Raises
    ------
    ValueError
        Naming the file, when it is missing, is not an ``.npz`` archive (empty, truncated, other data), lacks
        one of :data:`TRACE_KEYS`, or its arrays do not have ``nfev`` rows (when ``nfev`` is given).
    PermissionError
        When the file cannot be opened (an I/O error, not bad data).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"run trace {path} is missing")
    try:
        z = np.load(path, allow_pickle=False)
        try:
            files = getattr(z, "files", None)
            if files is None:
                raise ValueError("not an .npz archive of arrays")
            missing = [k for k in TRACE_KEYS if k not in files]
            if missing:
                raise ValueError(f"it lacks the array(s) {missing}")
            tr = {k: z[k] for k in TRACE_KEYS}
            if "violation" in files:  # optional: traces written before it was saved lack it
                tr["violation"] = z["violation"]
        finally:
            if hasattr(z, "close"):
                z.close()
    except PermissionError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"run trace {path} cannot be read: {exc or type(exc).__name__}") from None
    n = tr["f"].shape[0] if tr["f"].ndim == 1 else -1
    if nfev is not None and n != nfev:
        raise ValueError(f"run trace {path} holds {n} evaluations, its run record says nfev={nfev}")
    tr.setdefault("violation", np.zeros(max(n, 0)))
    if (tr["index"].shape != (n,) or tr["best"].shape != (n,) or tr["X"].ndim != 2 or tr["X"].shape[0] != n
            or tr["violation"].shape != (n,)):
        raise ValueError(f"run trace {path} has inconsistent shapes index{tr['index'].shape}, f{tr['f'].shape}, "
                         f"best{tr['best'].shape}, X{tr['X'].shape}, violation{tr['violation'].shape}")
    return tr


def read_result(path: str | pathlib.Path) -> dict | None:
    """A run's result record, or ``None`` when the file does not exist.

    Raises
    ------
    ValueError
        Naming the file, when it is not UTF-8 JSON, or not a run record (an object with a ``"fingerprint"``
        string and a ``"row"`` object holding :data:`SUMMARY_COLUMNS`).
    OSError
        When it cannot be read (a folder in its place, no permission): an I/O error naming the path.
    """
    path = pathlib.Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    try:
        rec = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"run file {path} is not JSON text: {exc}") from None
    if not (isinstance(rec, dict) and isinstance(rec.get("fingerprint"), str) and isinstance(rec.get("row"), dict)):
        shown = repr(rec) if len(repr(rec)) < 80 else repr(rec)[:77] + "..."
        raise ValueError(f"run file {path} is not a run record (a JSON object with 'fingerprint' and 'row'), "
                         f"got {shown}")
    missing = [c for c in SUMMARY_COLUMNS if c not in rec["row"]]
    if missing:
        raise ValueError(f"run file {path}: its 'row' lacks the column(s) {missing}")
    return rec


def _row(run: RunSpec) -> dict:
    return {"problem": run.problem.name, "objective": run.problem.objective, "road": run.problem.road,
            "optimizer": run.optimizer.name, "method": run.optimizer.method, "seed_index": run.seed_index,
            "seed": run.seed, "budget": run.budget, "nfev": None, "best_f": None, "f_ref": None, "gap": None,
            "feasible": None, "violation": None, "k_c": None, "c_c": None, "k_s": None, "c_s": None,
            "wall_s": None, "error": None}


def _record(run: RunSpec, row: dict, tb: str | None) -> dict:
    return {"fingerprint": run.fingerprint, "definition": run.definition, "row": row, "traceback": tb}


def _check_result(res, budget: int, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The optimiser's history as arrays (``f, best, X, violation``), checked against the contract
    (``ValueError`` if broken)."""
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


def execute_run(run: RunSpec, out_dir: str | pathlib.Path) -> dict:
    """Run one (problem, optimiser, seed) and write its trace and result files; never raises on a failing run.

    An exception from the problem, the optimiser or the result checks is recorded in the run's ``.json``
    (``row["error"] = "Type: message"`` and the full traceback) instead of propagating.

    Returns
    -------
    dict
        The run's summary row (:data:`SUMMARY_COLUMNS`).
    """
    import optimizers

    out_dir = pathlib.Path(out_dir)
    json_path, npz_path = run_paths(run, out_dir)
    row = _row(run)
    tb = trace = None
    try:
        load_references(out_dir)  # solved once by the sweep, not again in every worker
        prob = run.problem.make()
        f_obj = prob.objective(run.problem.objective)
        g = prob.constraint_function()  # None for box-bounded problems: minimize's unconstrained path
        t0 = time.perf_counter()
        res = optimizers.minimize(run.optimizer.method, f_obj, prob.bounds, budget=run.budget, seed=run.seed,
                                  constraints=g, **run.optimizer.kwargs)
        wall = time.perf_counter() - t0
        f, best, X, violation = _check_result(res, run.budget, prob.bounds.shape[0])
        # on a constrained problem the constrained reference: the best FEASIBLE design
        f_ref = float(prob.reference(run.problem.objective).fun)
        buf = io.BytesIO()
        np.savez(buf, index=np.arange(1, f.size + 1), f=f, best=best, X=X, violation=violation)
        trace = buf.getvalue()
        x = np.asarray(res.x, dtype=float)
        feasible = bool(res.feasible)
        # the gap of the best FEASIBLE value; a run that never found a feasible design has none (row: feasible
        # False, gap empty) and counts as reaching no target
        row.update(nfev=int(res.nfev), best_f=float(res.fun), f_ref=f_ref,
                   gap=(float(res.fun) - f_ref) / abs(f_ref) if feasible else None, feasible=feasible,
                   violation=float(res.violation), wall_s=wall, **{n: float(v) for n, v in zip(prob.names, x)})
    except Exception as exc:  # a failing run is recorded, the sweep goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
    # Outside the try: a file that cannot be written is an I/O error of the sweep (exit 74), not a failed run.
    if trace is not None:
        atomic_write_bytes(npz_path, trace)
    atomic_write_text(json_path, json.dumps(_record(run, row, tb), indent=1))
    return row


REFERENCES_FILE = "references.json"


def load_references(out_dir: str | pathlib.Path) -> None:
    """Make the sweep's shared reference optima (``references.json``) known to this process, if there are any."""
    from qcar_gym.problems.paper.problem import import_references

    path = pathlib.Path(out_dir) / REFERENCES_FILE
    data = _read_references(path)
    try:
        import_references(data)
    except (TypeError, KeyError, AttributeError, ValueError) as exc:
        raise ValueError(f"{path} does not hold reference optima ({type(exc).__name__}: {exc}); delete it and "
                         "the next sweep solves them again") from None


def _read_references(path: pathlib.Path) -> dict:
    """The parsed ``references.json`` (``{}`` when there is none); damaged files raise ``ValueError`` naming it."""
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
    """Solve the reference optima the runs need once, here, and save them to ``references.json`` for the
    workers and the report (off the paper scenario the reference solver takes seconds to minutes per
    objective; the paper preset's are in the package cache). A problem that cannot even be built is left to
    its runs, which record the error."""
    from qcar_gym.metrics.definitions import MIXED_TERMS
    from qcar_gym.problems.paper.problem import _load_cache, export_references

    load_references(out_dir)
    path = out_dir / REFERENCES_FILE
    data = _read_references(path)
    for spec in {run.problem.name: run.problem for run in runs}.values():
        try:
            prob = spec.make()
        except Exception:  # noqa: BLE001 - recorded by each of its runs
            continue
        # the paper problem: the ideal point too (the report's Table 1 shows J_mixed); the ride problem: its
        # objective's constrained reference (under a second each)
        names = {spec.objective, *MIXED_TERMS} if spec.problem == "paper" else {spec.objective}
        if prob.fingerprint() in _load_cache():
            continue
        if progress and not names <= set(data.get(prob.fingerprint(), {})):
            print(f"qcar bench: solving the reference optima of problem {spec.name!r} once (not in the package "
                  "cache; seconds to minutes)", file=sys.stderr)
        try:
            exported = export_references(prob, sorted(names))
        except ValueError:  # e.g. a ride scenario without any feasible design: recorded by each of its runs
            continue
        for fp, entry in exported.items():
            data.setdefault(fp, {}).update(entry)
    if data:
        atomic_write_text(path, json.dumps(data, indent=1))


def damage(run: RunSpec, out_dir: str | pathlib.Path) -> str | None:
    """Why a run's saved files cannot be used (a damaged record or trace), or ``None`` when they are fine or
    simply absent, failed or of another definition.

    A folder where one of the run's files should be is not damage the sweep can repair by rerunning the run:
    it raises ``IsADirectoryError`` naming the path (an I/O error).
    """
    json_path, npz_path = run_paths(run, pathlib.Path(out_dir))
    for p in (json_path, npz_path):
        if p.exists() and not p.is_file():
            raise IsADirectoryError(errno.EISDIR, "a folder is where a run's file should be", str(p))
    try:
        rec = read_result(json_path)
    except ValueError as exc:
        return str(exc)
    if rec is None or rec["fingerprint"] != run.fingerprint or rec["row"].get("error") is not None:
        return None
    try:
        read_trace(npz_path, nfev=rec["row"].get("nfev"))
    except ValueError as exc:
        return str(exc)
    return None


def is_finished(run: RunSpec, out_dir: str | pathlib.Path) -> bool:
    """Whether ``run`` has a successful result with the same definition and a readable trace of ``nfev`` rows."""
    json_path, _ = run_paths(run, pathlib.Path(out_dir))
    if damage(run, out_dir) is not None:
        return False
    rec = read_result(json_path)
    return rec is not None and rec["fingerprint"] == run.fingerprint and rec["row"].get("error") is None


def collect_rows(config: ExperimentConfig, out_dir: str | pathlib.Path) -> list[dict]:
    """Summary rows of the config's runs that have a readable result file matching their definition, in plan
    order (a damaged one is left out, like a missing one: the sweep reruns it)."""
    rows = []
    for run in plan_runs(config):
        try:
            rec = read_result(run_paths(run, pathlib.Path(out_dir))[0])
        except ValueError:
            continue
        if rec is not None and rec["fingerprint"] == run.fingerprint:
            rows.append(rec["row"])
    return rows


def write_summary(config: ExperimentConfig, out_dir: str | pathlib.Path) -> pathlib.Path:
    """Rebuild ``summary.csv`` from the per-run files (atomically)."""
    out_dir = pathlib.Path(out_dir)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in collect_rows(config, out_dir):
        w.writerow({k: ("" if row.get(k) is None else (repr(row[k]) if isinstance(row[k], float) else row[k]))
                    for k in SUMMARY_COLUMNS})
    path = out_dir / "summary.csv"
    atomic_write_text(path, buf.getvalue())
    return path


def read_summary(path: str | pathlib.Path) -> list[dict[str, str]]:
    """Rows of a ``summary.csv`` as dicts of strings."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@functools.cache
def _package_versions() -> tuple[tuple[str, str | None], ...]:
    # read once per process: each metadata lookup scans site-packages (about 20 ms CPU for the eleven, measured)
    out = []
    for name in _VERSIONED:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


def environment() -> dict:
    """Package versions, Python and machine description, command line and UTC time."""
    versions = dict(_package_versions())
    return {"time_utc": datetime.now(UTC).isoformat(timespec="seconds"), "argv": sys.argv,
            "python": sys.version, "platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor(), "cpu_count": os.cpu_count(), "packages": versions}


# Sweep ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    out_dir : pathlib.Path
    n_runs, n_skipped, n_ran, n_failed : int
        Runs in the plan, skipped as already finished, run now, and failed in the final summary.
    wall_s : float
        Wall time of this invocation [s].
    """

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


def _save_metadata(config: ExperimentConfig, out_dir: pathlib.Path, config_text: str | None) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    if config_text is not None:
        atomic_write_text(out_dir / "config.toml", config_text)
    atomic_write_text(out_dir / "config.json", json.dumps(config.to_dict(), indent=1))
    atomic_write_text(out_dir / "environment.json", json.dumps(environment(), indent=1))


def _failure_row(run: RunSpec, out_dir: pathlib.Path, exc: BaseException, tb: str | None = None) -> dict:
    """Record a run whose worker died (the run function itself never raises)."""
    row = _row(run)
    row["error"] = f"{type(exc).__name__}: {exc}"
    tb = tb if tb is not None else "".join(traceback.format_exception(exc))
    atomic_write_text(run_paths(run, out_dir)[0], json.dumps(_record(run, row, tb), indent=1))
    return row


# Output-folder lock ---------------------------------------------------------------------------------------------
def _read_lock(path: pathlib.Path) -> dict | None:
    try:
        holder = json.loads(path.read_text())
    except (FileNotFoundError, ValueError):  # gone, or empty / half-written / not ours
        return None
    return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else None


def _alive(holder: dict) -> bool:
    """Whether the lock's holder may still run (a pid on another host cannot be checked: assumed alive)."""
    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(holder["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


@contextlib.contextmanager
def output_lock(out_dir: pathlib.Path):
    """Hold ``out_dir``'s lock (:data:`LOCK_FILE`, holding ``{"pid", "host"}``) while the block runs.

    A lock whose holder is a dead process on this host (e.g. a sweep killed with ``kill -9``), or that is empty
    or unreadable, is stale and taken over. A live holder raises :class:`OutputLocked`: two sweeps writing one
    folder would leave a summary of one config beside the report of another.
    """
    path = out_dir / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _read_lock(path)
            if holder is not None and holder != me and _alive(holder):
                raise OutputLocked(
                    f"the output folder {out_dir} is in use by another qcar bench (pid {holder['pid']} on "
                    f"{holder.get('host')}; lock file {path}): wait for it to end or choose another --out (if "
                    "no such sweep runs, delete the lock file)") from None
            path.unlink(missing_ok=True)  # stale: its holder is dead
            continue
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    else:
        raise OutputLocked(f"could not take the lock {path}: other processes keep taking it")
    try:
        yield path
    finally:
        if _read_lock(path) == me:
            path.unlink(missing_ok=True)


# Local workers ---------------------------------------------------------------------------------------------------
def _watch_parent(parent_pid: int) -> None:
    """Start a daemon thread that ends this worker process as soon as the sweep's process is gone.

    Without it, a sweep killed with ``kill -9`` leaves its workers running (they finish their run, then wait
    forever for work). The parent's death re-parents the worker, so ``os.getppid()`` changes.
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="qcar-parent-watchdog", daemon=True).start()


def _worker_main(conn, parent_pid: int) -> None:
    """A local worker: receive ``(fn, run, out_dir)``, send back ``("ok", row)`` or ``("raised", exc, tb)``;
    ``None`` ends it."""
    import signal

    _watch_parent(parent_pid)
    # Ctrl-C in a terminal reaches the whole process group: the sweep's process alone decides, and ends us.
    # SIGINT was blocked from our first instruction (inherited from _Worker.start); ignore it, then unblock.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, run, out_dir = msg
        try:
            reply = ("ok", fn(run, out_dir))
        except BaseException as exc:  # noqa: BLE001 - reported to the sweep, which decides
            reply = ("raised", exc, traceback.format_exc())
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - e.g. an exception that cannot be pickled
            conn.send(("raised", RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}"), str(exc)))


class _Worker:
    """One spawned worker process and the parent's end of its pipe."""

    def __init__(self, ctx) -> None:
        self.conn, self._child = ctx.Pipe()
        # spawn: workers start clean (no inherited torch/OpenMP state); they import the packages themselves.
        self.proc = ctx.Process(target=_worker_main, args=(self._child, os.getpid()), name="qcar-bench-worker")
        self.run: RunSpec | None = None

    def start(self) -> None:
        """Start the process with SIGINT blocked, so that a Ctrl-C while it imports does not kill it half-way
        (it ignores SIGINT once running); blocked here, a Ctrl-C reaches the sweep right after the start."""
        import signal

        blocking = hasattr(signal, "pthread_sigmask")
        if blocking:
            old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self.proc.start()
        finally:
            if blocking:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
            self._child.close()

    def submit(self, run, out_dir: pathlib.Path, fn=None) -> None:
        # execute_run is looked up at call time (a replaced one, e.g. in tests, is what runs; pickled by name)
        self.conn.send((execute_run if fn is None else fn, run, out_dir))
        self.run = run

    def stop(self, timeout: float) -> None:
        with contextlib.suppress(Exception):
            self.conn.send(None)
        if self.proc.pid is not None:  # started
            self.proc.join(timeout)
            if self.proc.is_alive():
                self.proc.terminate()
                self.proc.join(10)
        self.conn.close()


def _iter_local(pending: list, out_dir: pathlib.Path, jobs: int, fn=None, on_failure=None, feed=None):
    """Run ``pending`` on ``jobs`` spawned worker processes, yielding ``(run, row)`` as they finish.

    ``fn(item, out_dir)`` runs one item (default :func:`execute_run` on a :class:`RunSpec`; a module-level
    function, pickled by name, that records its own failures instead of raising) and ``on_failure(item,
    out_dir, exc, tb)`` gives the result of an item whose worker died or raised (default :func:`_failure_row`).
    ``feed()``, when given, is called whenever the queue has run dry (at the start, and after the consumer has
    seen each result) and returns more items (possibly none): work that depends on earlier results runs
    on the same workers (the amortised track, :mod:`experiments.amortised`, feeds its stages this way). The
    iteration ends when no item is running and neither the queue nor ``feed`` has any.

    Each worker has its own pipe and runs one run at a time, so a worker that dies (killed, out of memory,
    segfault) is exactly its run's failure: that run is recorded as failed, a fresh worker takes its place, and
    every other run goes on undisturbed (a process pool breaks as a whole and leaves the crash to be found by
    rerunning suspects). Workers start as items need them, at most ``jobs``. On Ctrl-C / SIGTERM / close, the
    queued runs are dropped and the running ones ended at once; their files are written atomically, so an ended
    run leaves at most a temporary file.
    """
    on_failure = _failure_row if on_failure is None else on_failure
    queue = list(pending)

    def more(feeding: bool) -> bool:
        if not queue and feeding and feed is not None:
            queue.extend(feed())
        return bool(queue)

    if jobs == 1:
        while more(True):
            run = queue.pop(0)
            yield run, (execute_run if fn is None else fn)(run, out_dir)
        return
    ctx = multiprocessing.get_context("spawn")
    workers: list[_Worker] = []
    clean_end = False

    def dispatch(feeding: bool) -> None:
        """Give queued items to free workers, starting workers (up to ``jobs``) as needed."""
        while more(feeding):
            w = next((w for w in workers if w.run is None), None)
            if w is None:
                if len(workers) >= jobs:
                    return
                w = _Worker(ctx)
                workers.append(w)  # listed before it starts: an interrupt in start() still stops it
                w.start()
            w.submit(queue.pop(0), out_dir, fn)

    try:
        dispatch(True)
        while any(w.run is not None for w in workers):
            busy = [w for w in workers if w.run is not None]
            ready = set(multiprocessing.connection.wait([x for w in busy for x in (w.conn, w.proc.sentinel)]))
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                run, w.run = w.run, None
                reply = None
                if w.conn in ready:
                    with contextlib.suppress(EOFError, OSError):
                        reply = w.conn.recv()
                if reply is None:  # the process died without answering: a fresh worker takes its place
                    w.proc.join(10)
                    row = on_failure(run, out_dir, BrokenProcessPool(
                        f"the worker process running this run died (exit code {w.proc.exitcode})"), None)
                    workers.remove(w)
                    w.stop(0)
                elif reply[0] == "ok":
                    row = reply[1]
                else:
                    exc, tb = reply[1], reply[2]
                    if isinstance(exc, OSError):  # the worker could not write the run's files: I/O error
                        raise exc
                    row = on_failure(run, out_dir, exc, tb)
                dispatch(False)  # keep the workers busy while the consumer looks at the result
                yield run, row
                dispatch(True)  # what the consumer's decisions added
        clean_end = True
    finally:
        for w in workers:
            w.stop(10 if clean_end else 0)


# Dask ----------------------------------------------------------------------------------------------------------
def _scheduler_lost(client) -> bool:
    if client.status != "running":
        return True
    try:
        client.scheduler_info()  # cached; a lost scheduler shows in the status first
        client.run_on_scheduler(os.getpid)
    except Exception:  # noqa: BLE001 - any failure to talk to it
        return True
    return False


def _wait_for_workers(client, scheduler: str) -> None:
    """Wait for the scheduler's first worker, saying so on stderr every :data:`NO_WORKER_NOTICE_S` seconds."""
    waited = 0.0
    while not client.scheduler_info().get("workers"):
        print(f"qcar bench: the Dask scheduler {scheduler} has no workers; waiting for one (start one with "
              f"`dask worker {scheduler}`; waited {waited:.0f} s; Ctrl-C stops)", file=sys.stderr, flush=True)
        try:
            client.wait_for_workers(1, timeout=NO_WORKER_NOTICE_S)
        except TimeoutError:
            waited += NO_WORKER_NOTICE_S
            if client.status != "running":
                raise ClusterUnavailable(f"lost the Dask scheduler {scheduler} while waiting for workers") from None
        else:
            return


def _iter_dask(pending: list[RunSpec], out_dir: pathlib.Path, scheduler: str):
    try:
        from distributed import Client
        from distributed import as_completed as dask_as_completed
    except ImportError as exc:
        raise ClusterUnavailable(f'--scheduler needs Dask: pip install "qcar-gym[dask]" ({exc})') from None
    try:
        client = Client(scheduler)
    except (OSError, TimeoutError, ValueError) as exc:  # TimeoutError is an OSError; ValueError: bad address
        raise ClusterUnavailable(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
    with client:
        _wait_for_workers(client, scheduler)
        # an absolute path: the workers' working directories may differ from ours
        futures = {client.submit(execute_run, run, str(out_dir.resolve()), pure=False): run for run in pending}
        try:
            for fut in dask_as_completed(list(futures)):
                run = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001
                    if _scheduler_lost(client):  # every run in flight is lost with it: not their failure
                        raise ClusterUnavailable(
                            f"lost the Dask scheduler {scheduler!r} mid-sweep ({type(exc).__name__}: {exc}); the "
                            "finished runs are kept: rerun the same command to resume") from None
                    if isinstance(exc, OSError) and getattr(exc, "filename", None):
                        raise  # a worker could not write the run's files: an I/O error of the sweep
                    row = _failure_row(run, out_dir, exc)  # e.g. its worker died (KilledWorker): record, go on
                yield run, row
        except BaseException:  # Ctrl-C, SIGTERM, lost scheduler: queued runs are dropped at once
            with contextlib.suppress(Exception):
                client.cancel(list(futures), force=True)
            raise


# Sweep ----------------------------------------------------------------------------------------------------------
def run_cost(run: RunSpec) -> float:
    """Expected relative wall time of a run (:data:`EXPECTED_COST` x budget), for the progress bar."""
    return EXPECTED_COST.get(run.optimizer.method, 1.0) * run.budget


def execution_order(runs: list[RunSpec]) -> list[RunSpec]:
    """The runs seed-major (every problem x optimiser of seed 0, then of seed 1, ...).

    The plan (and the files) are problem-major, but run in that order a sweep spends a long block on one
    optimiser, then another: the RL block is 5-8x slower, so the ETA swung from an hour to a minute. Interleaved,
    each stretch of the sweep has the same mix of methods, and the bar is weighted by :func:`run_cost`, so the
    rate it extrapolates stays steady. (Results do not depend on the order: each run has its own seed.)
    """
    return sorted(runs, key=lambda r: r.seed_index)  # stable: problem, then optimiser within a seed


def run_sweep(config: ExperimentConfig, *, jobs: int = 1, scheduler: str | None = None, progress: bool = True,
              config_text: str | None = None) -> SweepResult:
    """Run every unfinished run of ``config`` and rebuild ``summary.csv``.

    Parameters
    ----------
    config : ExperimentConfig
    jobs : int
        Local worker processes ("spawn" start method: a script calling this with ``jobs > 1`` needs the
        ``if __name__ == "__main__":`` guard); 1 runs in this process. Ignored with ``scheduler``. A worker that
        dies fails only its own run; workers end themselves when this process dies.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://HOST:PORT``); its workers must have this package
        installed and see ``config.out`` (a shared file system), since they write the run files.
    progress : bool
        Show a tqdm progress bar (weighted by each run's expected cost, with ETA) on stderr.
    config_text : str, optional
        The config file's text, saved as ``config.toml``.

    Raises
    ------
    OutputLocked
        Another live sweep holds ``config.out``.
    ClusterUnavailable
        The scheduler cannot be reached or was lost (the finished runs are kept).
    OSError
        A local file or folder cannot be read or written (``filename`` names it).
    ValueError
        Bad arguments, or a damaged ``references.json``.
    KeyboardInterrupt
        Interrupted: queued runs are dropped, running ones ended; ``summary.csv`` lists the finished runs.
    """
    from tqdm.auto import tqdm

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler):
        raise ValueError(f"scheduler must be an address string such as 'tcp://HOST:PORT', got {scheduler!r}")
    t0 = time.perf_counter()
    out_dir = pathlib.Path(config.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "the output folder (--out) is an existing file", str(out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    with output_lock(out_dir):
        _save_metadata(config, out_dir, config_text)
        runs = plan_runs(config)
        pending = []
        for r in runs:
            why = damage(r, out_dir)
            if why is not None:
                print(f"qcar bench: {why}: running it again", file=sys.stderr)
            if why is not None or not is_finished(r, out_dir):
                pending.append(r)
        share_references(pending, out_dir, progress=progress)
        pending = execution_order(pending)
        n_failed_now = 0
        done = len(runs) - len(pending)
        total_cost = sum(run_cost(r) for r in runs)
        with tqdm(total=total_cost, initial=total_cost - sum(run_cost(r) for r in pending), desc="qcar bench",
                  disable=not progress, dynamic_ncols=True,
                  bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]") as bar:
            bar.set_postfix_str(f"runs {done}/{len(runs)}, failed=0", refresh=False)
            it = _iter_dask(pending, out_dir, scheduler) if scheduler else _iter_local(pending, out_dir, jobs)
            try:
                for run, row in it:
                    n_failed_now += row["error"] is not None
                    done += 1
                    bar.set_postfix_str(f"runs {done}/{len(runs)}, failed={n_failed_now}", refresh=False)
                    bar.update(run_cost(run))
            finally:  # also after Ctrl-C / SIGTERM: stop the workers, then list the runs finished so far
                it.close()
                write_summary(config, out_dir)
        n_failed = sum(1 for r in collect_rows(config, out_dir) if r["error"] is not None)
    return SweepResult(out_dir=out_dir, n_runs=len(runs), n_skipped=len(runs) - len(pending), n_ran=len(pending),
                       n_failed=n_failed, wall_s=time.perf_counter() - t0)


__all__ = [
    "EXPECTED_COST",
    "LOCK_FILE",
    "MAX_EXIT_STATUS",
    "REFERENCES_FILE",
    "SUMMARY_COLUMNS",
    "TRACE_KEYS",
    "ClusterUnavailable",
    "OutputLocked",
    "RunSpec",
    "SweepResult",
    "atomic_write_text",
    "collect_rows",
    "damage",
    "environment",
    "execute_run",
    "execution_order",
    "is_finished",
    "load_references",
    "output_lock",
    "plan_runs",
    "read_result",
    "read_summary",
    "read_trace",
    "run_cost",
    "run_paths",
    "run_seed",
    "run_sweep",
    "share_references",
    "write_summary",
]
