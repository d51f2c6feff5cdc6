"""Every long job under injected faults, the same on every track (single-objective sweep, MO track, RL control
track, amortised track, dataset build): the folder lock, damaged files, a dead worker, SIGTERM / Ctrl-C and kill
-9, failed writes; and the single sweep's own I/O errors and Dask paths.

Tests that need a real process tree run ``python -m qcar_gym.cli`` in a subprocess with a timeout; the others call
:func:`qcar_gym.cli.main` or the tracks in-process on tiny jobs.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from experiments import config as cfg
from experiments.infra.dask import NO_WORKER_NOTICE_S  # noqa: F401 - monkeypatched below by name
from experiments.infra.lock import LOCK_FILE, output_lock
from qcar_gym.cli import main as qcar_main
from qcar_gym.utils import exitcodes
from tests.support import sweep as runner
from tests.support.workers import VICTIM_ENV

ROOT = pathlib.Path(__file__).resolve().parents[2]
HAS_PROC = pathlib.Path("/proc/self/stat").exists()

# The tracks: a tiny job of each, as qcar arguments ------------------------------------------------------------------
MO = """[experiment]
track = "mo"
budget = {budget}
seeds = {seeds}
out = "{out}"
[[fronts]]
pair = ["HA", "SD"]
[[methods]]
name = "random"
"""
AMORTISED = """[experiment]
out = "{out}"
master_seed = 3
[[amortised]]
name = "tiny"
test_size = 2
budget = {budget}
seeds = {seeds}
methods = ["random"]
dataset_sizes = [1]
penalty = 100.0
[amortised.ranges]
road_class = ["A", "B"]
speed = [10.0, 20.0]
"""
CONTROL = """[experiment]
track = "control"
steps = {budget}
seeds = {seeds}
out = "{out}"
eval_episodes = 4
checkpoints = 1
[[tasks]]
actuator = "suspension"
T = 50
[[agents]]
name = "lqr"
algorithm = "tests.support.control_agents:LQRAgent"
"""
TRACKS = ("single", "mo", "control", "amortised", "dataset")


def track_args(track: str, out: pathlib.Path, *, budget: int = 20, seeds: int = 2, jobs: int = 1) -> list[str]:
    """``qcar`` arguments of a tiny job of ``track`` writing into ``out`` (a config file beside it when needed)."""
    common = ["--no-progress", "--jobs", str(jobs)]
    if track == "single":
        return ["bench", "--optimizers", "random", "--objectives", "mixed", "--seeds", str(seeds), "--budget",
                str(budget), "--out", str(out), "--no-figures", *common]
    if track == "dataset":  # paper conditions: the shipped references do not cover them, each row is a solve
        return ["dataset", "--problem", "paper", "--objective", "HA", "--n", str(seeds), "--seed", str(budget),
                "--out", str(out), *common]
    path = out.parent / f"{out.name}-{track}.toml"
    template = {"mo": MO, "control": CONTROL}.get(track, AMORTISED)
    path.write_text(template.format(out=out.as_posix(), budget=budget, seeds=seeds))
    return ["bench", "--config", str(path), "--no-figures", *common]


def _content(path: pathlib.Path):
    """A record's content without the times that differ between two runs of the same item."""
    if path.suffix != ".json":
        return path.read_bytes()
    rec = json.loads(path.read_text())
    for d in (rec, rec.get("row") or {}):
        for key in ("wall_s", "cpu_s"):
            d.pop(key, None)
    return rec


def records(track: str, out: pathlib.Path) -> list[pathlib.Path]:
    """The files that hold a track's finished items (run records, method records, dataset rows)."""
    if track == "dataset":
        return [out / "rows.jsonl"] if (out / "rows.jsonl").exists() else []
    if track == "amortised":
        return sorted((out / "amortised").rglob("seed-*.json")) if (out / "amortised").exists() else []
    return sorted((out / "runs").rglob("*.json")) if (out / "runs").exists() else []


def _is_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


# The folder lock, on every track --------------------------------------------------------------------------------
@pytest.mark.parametrize("track", TRACKS)
def test_a_live_job_holds_the_folder(track, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK_FILE).write_text(json.dumps({"pid": holder.pid, "host": socket.gethostname()}))
        assert qcar_main(track_args(track, out)) == exitcodes.EXIT_TEMPFAIL
        err = capsys.readouterr().err
        assert f"pid {holder.pid}" in err and str(out) in err
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # refused before touching anything
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("content", ["", "not json", '{"pid": "x"}'])
def test_an_unreadable_lock_is_stale(tmp_path, content):
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_FILE).write_text(content)
    with output_lock(out) as path:
        assert json.loads(path.read_text()) == {"pid": os.getpid(), "host": socket.gethostname()}
    assert not path.exists()


# Damaged files: detected, said, done again -------------------------------------------------------------------------
def _damage(track: str, out: pathlib.Path) -> pathlib.Path:
    """Damage one finished item's file the way an interruption or a full disk would; returns the file."""
    if track == "dataset":  # a cut line, a line of another index and a line of the wrong shape
        path = out / "rows.jsonl"
        lines = path.read_text().splitlines()
        path.write_text("\n".join([lines[0][: len(lines[0]) // 2], '{"index": 7, "row": {}}', '{"index": 1}',
                                   *lines[2:]]) + "\n")
        return path
    if track == "amortised":
        path = records(track, out)[0]
        path.write_text(path.read_text()[:40])
        return path
    path = records(track, out)[0].with_suffix(".npz")
    path.write_bytes(path.read_bytes()[:100])  # a truncated trace
    return path


@pytest.mark.parametrize("track", TRACKS)
def test_a_damaged_file_is_named_and_its_item_done_again(track, tmp_path, capsys):
    out = tmp_path / "out"
    args = track_args(track, out)
    assert qcar_main(args) == 0
    before = {p: _content(p) for p in records(track, out)}
    damaged = _damage(track, out)
    capsys.readouterr()
    assert qcar_main(args) == 0
    err = capsys.readouterr().err
    if track != "amortised":  # the sweeps and the build say why they do an item again; a bad method file is redone
        assert str(damaged) in err and "again" in err
    if track == "dataset":  # both rows solved (again), the rows file cleaned: one usable line per condition
        rows = [json.loads(line) for line in damaged.read_text().splitlines()]
        assert [r["index"] for r in rows] == [0, 1] and all(r["row"]["fingerprint"] for r in rows)
    else:
        assert {p: _content(p) for p in records(track, out)} == before  # the same item again: the same record
        if track in ("single", "mo", "control"):
            assert damaged.stat().st_size > 100


def test_the_report_names_a_damaged_trace(tmp_path, capsys):
    for track in ("single", "mo"):
        out = tmp_path / track
        assert qcar_main(track_args(track, out)) == 0
        damaged = _damage(track, out)
        capsys.readouterr()
        status = qcar_main(["report", str(out), "--no-figures"])
        err = capsys.readouterr().err
        if track == "single":
            assert status == exitcodes.EXIT_USAGE and str(damaged) in err
        else:  # the MO report leaves a damaged run out of its statistics (the sweep reruns it)
            assert status == 0 and "| random | 1 |" in (out / "report.md").read_text()


@pytest.mark.parametrize("damage", ["empty", "truncated", "short", "no-X"])
def test_a_damaged_trace_is_not_finished_and_is_rerun(tmp_path, capsys, damage):
    out = tmp_path / "out"
    assert qcar_main(track_args("single", out)) == 0
    run = runner.plan_runs(cfg.read_saved_config(out))[1]
    json_path, npz_path = runner.run_paths(run, out)
    good = npz_path.read_bytes()
    nfev = json.loads(json_path.read_text())["row"]["nfev"]
    if damage == "empty":
        npz_path.write_bytes(b"")
    elif damage == "truncated":
        npz_path.write_bytes(good[: len(good) // 2])
    else:
        with np.load(npz_path) as z:
            arrays = {k: z[k] for k in z.files}
        if damage == "short":
            arrays = {k: v[:-1] for k, v in arrays.items()}
        else:
            del arrays["X"]
        np.savez(npz_path, **arrays)
    assert not runner.is_finished(run, out)
    res = runner.run_sweep(cfg.read_saved_config(out), progress=False)
    assert res.n_ran == 1 and runner.is_finished(run, out)
    assert runner.read_trace(npz_path, nfev=nfev)["f"].shape == (nfev,)
    assert npz_path.read_bytes() == good  # the same run again: the same trace


@pytest.mark.parametrize("content", [b"\x89PNG\x00\xff\xfe", b"[]", b'{"fingerprint": "abc"}', b"{}"])
def test_a_damaged_run_record_is_named(tmp_path, capsys, content):
    out = tmp_path / "out"
    assert qcar_main(track_args("single", out)) == 0
    json_path = runner.run_paths(runner.plan_runs(cfg.read_saved_config(out))[0], out)[0]
    json_path.write_bytes(content)
    with pytest.raises(ValueError, match=str(json_path)):
        runner.read_result(json_path)
    capsys.readouterr()
    assert qcar_main(["report", str(out)]) == exitcodes.EXIT_USAGE
    assert str(json_path) in capsys.readouterr().err
    assert runner.run_sweep(cfg.read_saved_config(out), progress=False).n_ran == 1  # the sweep runs it again
    assert runner.read_result(json_path)["row"]["error"] is None


@pytest.mark.parametrize("content", [b"\x00\xff binary", b"[1, 2]", b'{"x": 3}'])
def test_a_damaged_references_file_is_named(tmp_path, capsys, content):
    out = tmp_path / "out"
    assert qcar_main(track_args("single", out)) == 0
    (out / runner.REFERENCES_FILE).write_bytes(content)
    runner.run_paths(runner.plan_runs(cfg.read_saved_config(out))[0], out)[0].unlink()  # one run to do
    assert qcar_main(track_args("single", out)) == exitcodes.EXIT_USAGE
    assert str(out / runner.REFERENCES_FILE) in capsys.readouterr().err


# A dead worker fails only its own item, on every track ---------------------------------------------------------------
def _victim(track: str, tmp_path: pathlib.Path) -> str:
    return {"single": "mixed/random/seed-000", "mo": "paper-HA-SD/random/seed-000", "dataset": "row-0",
            "amortised": "random-0-0"}[track]


@pytest.mark.parametrize("track", ["single", "mo", pytest.param("dataset", marks=pytest.mark.slow),
                                   pytest.param("amortised", marks=pytest.mark.slow)])
def test_a_dead_worker_fails_only_its_own_item(track, tmp_path, capsys, monkeypatch):
    """Two items on two spawned workers, one worker dying (as if killed or out of memory): its item alone fails, the
    job goes on and says so (the dataset build stops at the end naming the condition, its other rows kept)."""
    from experiments.infra.sweep import RunTrack  # noqa: F401
    from experiments.tracks import dataset, mo, single
    from experiments.tracks.amortised import track as amortised
    from tests.support import workers

    monkeypatch.setenv(VICTIM_ENV, _victim(track, tmp_path))
    if track == "single":
        monkeypatch.setattr(single.SingleTrack, "execute", staticmethod(workers.single_or_die))
    elif track == "mo":
        monkeypatch.setattr(mo.MOTrack, "execute", staticmethod(workers.mo_or_die))
    elif track == "dataset":
        monkeypatch.setattr(dataset, "solve_item", workers.row_or_die)
    else:
        monkeypatch.setattr(amortised, "execute_piece", workers.piece_or_die)
    out = tmp_path / "out"
    status = qcar_main(track_args(track, out, seeds=2, jobs=2))
    err = capsys.readouterr().err
    if track == "dataset":
        assert status == 1  # one failed condition
        assert "BrokenProcessPool" in err and "'m':" in err and "rerun the same command" in err
        assert len((out / "rows.jsonl").read_text().splitlines()) == 1  # the other row is kept
        return
    assert status == 1  # one failed item: the exit status counts it
    if track == "amortised":
        recs = [json.loads(p.read_text()) for p in records(track, out)]
        assert sum(r["error"] is not None and "BrokenProcessPool" in r["error"] for r in recs) == 1
        return
    rows = runner.read_summary(out / "summary.csv")
    failed = [r for r in rows if r["error"]]
    assert len(rows) == 2 and len(failed) == 1 and "BrokenProcessPool" in failed[0]["error"]


# Failed writes leave nothing half-written --------------------------------------------------------------------------
def test_a_failed_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    from qcar_gym.utils import fileio

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", full)
    target = tmp_path / "f.json"
    target.write_text("old")
    with pytest.raises(OSError, match="No space"):
        fileio.atomic_write_text(target, "new")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


@pytest.mark.parametrize("track", ["single", "dataset"])
def test_a_full_disk_is_an_io_error_and_leaves_no_temporary_file(track, tmp_path, capsys, monkeypatch):
    from qcar_gym.utils import fileio

    real = fileio.os.replace

    def full(src, dst):  # every atomic write fails at its last step, as a full disk would
        if str(dst).endswith((".npz", "card.json")):
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(fileio.os, "replace", full)
    out = tmp_path / "out"
    assert qcar_main(track_args(track, out)) == exitcodes.EXIT_IOERR
    assert "No space left on device" in capsys.readouterr().err
    assert not list(out.rglob("*.tmp")) and not list(out.rglob(".*.tmp"))


# The single sweep's local I/O errors: the path, exit 74 --------------------------------------------------------------
def test_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert qcar_main(track_args("single", f)) == exitcodes.EXIT_IOERR
    err = capsys.readouterr().err
    assert str(f) in err and "Dask" not in err


def test_a_folder_where_a_run_file_should_be(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "runs" / "mixed" / "random" / "seed-000.json").mkdir(parents=True)
    assert qcar_main(track_args("single", out)) == exitcodes.EXIT_IOERR
    assert str(out / "runs" / "mixed" / "random" / "seed-000.json") in capsys.readouterr().err


@pytest.mark.skipif(_is_root(), reason="root writes into read-only folders")
def test_read_only_folders(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert qcar_main(track_args("single", ro / "out")) == exitcodes.EXIT_IOERR
        assert str(ro / "out") in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


def test_report_that_cannot_be_written_names_the_path(tmp_path, capsys, monkeypatch):
    from experiments.report import single

    out = tmp_path / "out"
    assert qcar_main(track_args("single", out)) == 0

    def denied(path, text):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(single, "atomic_write_text", denied)
    assert qcar_main(["report", str(out), "--no-figures"]) == exitcodes.EXIT_IOERR
    assert str(out / "report.md") in capsys.readouterr().err


def test_reproduce_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert qcar_main(["reproduce", "--out", str(f)]) == exitcodes.EXIT_IOERR
    assert str(f) in capsys.readouterr().err


def test_a_binary_config_is_named(tmp_path, capsys):
    path = tmp_path / "cfg.toml"
    path.write_bytes(b"\x00\x9f\x92\x96 binary")
    assert qcar_main(["bench", "--config", str(path), "--out", str(tmp_path / "o")]) == exitcodes.EXIT_USAGE
    assert str(path) in capsys.readouterr().err


# Exit codes, the import structure, the progress order ----------------------------------------------------------------
def test_exit_codes_are_the_sysexits_values_and_above_bench_counts():
    assert (exitcodes.EXIT_USAGE, exitcodes.EXIT_UNAVAILABLE, exitcodes.EXIT_SOFTWARE, exitcodes.EXIT_IOERR,
            exitcodes.EXIT_INTERRUPTED, exitcodes.EXIT_TERMINATED) == (64, 69, 70, 74, 130, 143)
    assert exitcodes.EXIT_INTERRUPTED == 128 + signal.SIGINT and exitcodes.EXIT_TERMINATED == 128 + signal.SIGTERM
    codes = [v for k, v in vars(exitcodes).items() if k.startswith("EXIT_") and v]
    assert min(codes) > runner.MAX_EXIT_STATUS  # never a count of failed runs


def test_no_import_circle_and_a_light_evaluate():
    """``experiments.cli`` does not import ``qcar_gym.cli``; ``qcar evaluate`` loads nothing heavy."""
    code = (
        "import sys, experiments.cli\n"
        "assert 'qcar_gym.cli' not in sys.modules, 'experiments.cli imports qcar_gym.cli'\n"
        "from qcar_gym.cli import main\n"
        "assert main(['evaluate', '2500', '131.59', '16000', '980']) == 0\n"
        "heavy = [m for m in ('cma', 'scipy.stats', 'matplotlib', 'torch', 'stable_baselines3', 'dask',\n"
        "                     'distributed', 'tqdm', 'optimizers', 'scipy.optimize', 'scipy.linalg')\n"
        "         if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_runs_are_interleaved_and_weighted_by_expected_cost():
    c = cfg.config_from_dict({"experiment": {"seeds": 3, "budget": 10},
                              "problems": [{"objective": "HA"}, {"objective": "SD"}],
                              "optimizers": [{"name": "random"}, {"name": "rl"}]})
    track = runner.SingleTrack(c)
    order = track.order(runner.plan_runs(c))
    assert sorted(order, key=lambda r: r.stem) == sorted(runner.plan_runs(c), key=lambda r: r.stem)
    for k in range(3):  # every block of problems x optimisers holds each method once per problem, seed after seed
        block = order[4 * k: 4 * k + 4]
        assert {r.seed_index for r in block} == {k}
        assert sorted((r.problem.name, r.optimizer.name) for r in block) == [
            ("HA", "random"), ("HA", "rl"), ("SD", "random"), ("SD", "rl")]
    costs = {r.optimizer.method: track.cost(r) for r in order}
    assert costs["rl"] / costs["random"] == runner.EXPECTED_COST["rl"]


# Signals and dead parents, on every track (subprocesses) --------------------------------------------------------------
def _children(pid: int) -> list[int]:
    kids = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _running(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


def _start(track: str, out: pathlib.Path, jobs: int = 2) -> subprocess.Popen:
    """A long job of ``track`` in its own process group (a test's SIGINT reaches it and its workers only)."""
    budget = {"single": 500_000, "mo": 500_000, "control": 5_000_000, "amortised": 2_000_000, "dataset": 3}[track]
    args = track_args(track, out, budget=budget, seeds=6, jobs=jobs)
    return subprocess.Popen([sys.executable, "-m", "qcar_gym.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


@pytest.mark.skipif(not HAS_PROC, reason="needs /proc")
@pytest.mark.parametrize("track", TRACKS)
# Ctrl-C (SIGINT) is slow-marked: SIGTERM goes through the same KeyboardInterrupt path after its own handler
@pytest.mark.parametrize("how", ["SIGTERM", pytest.param("Ctrl-C", marks=pytest.mark.slow)])
def test_a_signal_stops_the_job_keeps_what_finished_and_ends_the_workers(track, how, tmp_path):
    out = tmp_path / "out"
    proc = _start(track, out)
    try:
        # started: the lock is taken and both workers are up (two spawn workers + multiprocessing's tracker)
        assert _wait_for(lambda: (out / LOCK_FILE).exists() and len(_children(proc.pid)) >= 3, 120)
        workers = _children(proc.pid)
        t0 = time.monotonic()
        if how == "SIGTERM":  # to the job's process only (kill PID)
            proc.send_signal(signal.SIGTERM)
        else:  # a terminal's Ctrl-C: SIGINT to the whole process group
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    expected = exitcodes.EXIT_TERMINATED if how == "SIGTERM" else exitcodes.EXIT_INTERRUPTED
    assert proc.returncode == expected, err
    assert time.monotonic() - t0 < 30  # queued work dropped at once, running work ended
    assert ("SIGTERM" in err) == (how == "SIGTERM") and "rerun the same command" in err
    assert "Traceback" not in err
    if track in ("single", "mo", "control"):
        assert (out / "summary.csv").is_file()  # rebuilt: lists the runs finished so far
    assert not (out / LOCK_FILE).exists()
    assert _wait_for(lambda: not any(_running(p) for p in workers), 15)


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="needs POSIX signal masks")
def test_every_worker_starts_with_sigint_blocked_the_first_one_too():
    """A worker starts with SIGINT blocked (a Ctrl-C to the process group while it imports would print a
    traceback), the first one too: multiprocessing's resource tracker, which starts with the first spawned
    process, unblocks SIGINT in the parent as it starts. In a fresh interpreter (no tracker yet), the parent's
    mask at each worker's spawn, which the worker inherits, is recorded."""
    code = ("import multiprocessing.util, os.path, pathlib, signal, sys, tempfile\n"
            "from experiments.infra.pool import iter_local\n"
            "spawn, blocked = multiprocessing.util.spawnv_passfds, []\n"
            "def record(path, args, passfds):\n"
            "    if any('spawn_main' in str(a) for a in args):\n"
            "        blocked.append(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()))\n"
            "    return spawn(path, args, passfds)\n"
            "multiprocessing.util.spawnv_passfds = record\n"
            "out = pathlib.Path(tempfile.mkdtemp())\n"
            "done = [r for r, _ in iter_local(['a', 'b', 'c'], out, 2, os.path.join, lambda *a: None)]\n"
            "print(sorted(done), blocked)\n")
    got = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert got.returncode == 0, got.stderr
    assert got.stdout.split() == ["['a',", "'b',", "'c']", "[True,", "True]"], got.stdout


def test_a_sigterm_while_a_worker_starts_leaves_no_traceback(monkeypatch, tmp_path, capfd):
    """A SIGTERM that arrives between a worker's spawn and the write of its start-up data (the sweep is ending)
    waits until the start is complete: the worker does not read a truncated pipe and print a traceback, and it is
    ended with the sweep."""
    import multiprocessing.util

    from experiments.infra.pool import iter_local
    from experiments.infra.signals import Terminated, sigterm_as_interrupt
    from tests.support.workers import single_or_die

    spawn = multiprocessing.util.spawnv_passfds
    pids = []

    def spawn_then_sigterm(path, args, passfds):
        pid = spawn(path, args, passfds)
        if any("spawn_main" in str(a) for a in args):  # a worker (not multiprocessing's resource tracker)
            pids.append(pid)
            os.kill(os.getpid(), signal.SIGTERM)  # to ourselves, right after the spawn
        return pid

    monkeypatch.setattr(multiprocessing.util, "spawnv_passfds", spawn_then_sigterm)
    with pytest.raises(Terminated), sigterm_as_interrupt():
        for _ in iter_local(["a", "b"], tmp_path, 2, single_or_die, lambda *a: None):
            pass
    assert pids and _wait_for(lambda: not any(_running(p) for p in pids), 15)
    time.sleep(0.2)
    assert "Traceback" not in capfd.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers are restored after the block


@pytest.mark.skipif(not HAS_PROC, reason="needs /proc")
def test_a_worker_ends_when_its_parent_is_killed():
    """The watchdog thread of a pool worker: its parent killed with SIGKILL, the worker exits by itself."""
    code = ("import os, subprocess, sys, time\n"
            "child = subprocess.Popen([sys.executable, '-c', 'import os, time; from experiments.infra.pool import "
            "watch_parent; watch_parent(os.getppid()); print(os.getpid(), flush=True); time.sleep(120)'],\n"
            "                         stdout=subprocess.PIPE, text=True)\n"
            "print(child.stdout.readline().strip(), flush=True)\n"
            "time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        assert _running(worker)
        parent.kill()
        parent.wait(10)
        assert _wait_for(lambda: not _running(worker), 10), "the worker outlived its parent"
    finally:
        parent.kill()


@pytest.mark.slow
@pytest.mark.skipif(not HAS_PROC, reason="needs /proc")
@pytest.mark.parametrize("track", TRACKS)
def test_kill_9_of_the_job_ends_its_workers_and_the_next_one_resumes(track, tmp_path):
    out = tmp_path / "out"
    proc = _start(track, out)
    try:
        assert _wait_for(lambda: (out / LOCK_FILE).exists() and len(_children(proc.pid)) >= 3, 120)
        workers = _children(proc.pid)
        proc.kill()
        proc.wait(10)
        assert _wait_for(lambda: not any(_running(p) for p in workers), 15), "workers outlived the job"
    finally:
        proc.kill()
    assert json.loads((out / LOCK_FILE).read_text())["pid"] == proc.pid  # stale lock left behind
    # the next job: a smaller sweep in the same folder; the dataset the same one (another is refused: its rows
    # would mix two datasets)
    again = {"budget": 3, "seeds": 6} if track == "dataset" else {"budget": 30, "seeds": 2}
    done = subprocess.run([sys.executable, "-m", "qcar_gym.cli", *track_args(track, out, jobs=2, **again)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr  # the stale lock is taken over and the job completes


# Dask: the single sweep and the MO track alike -----------------------------------------------------------------------
@pytest.mark.parametrize("track", ["single", "mo", "control"])
def test_dask_local_cluster_runs_the_track(track, tmp_path):
    distributed = pytest.importorskip("distributed")
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert qcar_main(track_args(track, local)) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("inproc://")  # no network
        assert qcar_main([*track_args(track, dask), "--scheduler", cluster.scheduler_address]) == 0

    def rows(out):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in runner.read_summary(out / "summary.csv")]

    assert rows(dask) == rows(local) and len(rows(local)) == 2


def test_dask_without_workers_says_so_and_waits(tmp_path, capsys, monkeypatch):
    distributed = pytest.importorskip("distributed")
    import threading

    from experiments.infra import dask

    monkeypatch.setattr(dask, "NO_WORKER_NOTICE_S", 0.5)
    config = cfg.with_overrides(cfg.load_config(None)[0], optimizers=["random"], objectives=["mixed"], seeds=1,
                                budget=10, out=str(tmp_path / "o"))
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        threading.Timer(1.5, lambda: cluster.scale(1)).start()
        res = runner.run_sweep(config, scheduler=cluster.scheduler_address, progress=False)
    assert (res.n_ran, res.n_failed) == (1, 0)
    assert "has no workers; waiting for one" in capsys.readouterr().err


def test_ioh_export_of_an_mo_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert qcar_main(track_args("mo", out)) == 0
    assert qcar_main(["report", str(out), "--ioh", str(tmp_path / "ioh")]) == exitcodes.EXIT_USAGE
    assert "--ioh exports single-objective runs" in capsys.readouterr().err
    assert not (tmp_path / "ioh").exists()


@pytest.mark.slow
def test_losing_the_dask_scheduler_is_an_unreachable_cluster(tmp_path):
    pytest.importorskip("distributed")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
            "--no-dashboard"]
    sched = subprocess.Popen(dask, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                               "--no-dashboard"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = tmp_path / "out"
    try:
        bench = subprocess.Popen([sys.executable, "-m", "qcar_gym.cli",
                                  *track_args("single", out, budget=20000, seeds=6), "--scheduler", address],
                                 cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert _wait_for(lambda: (out / "runs").exists() and any((out / "runs").rglob("*.json")), 120)
        sched.kill()
        _, err = bench.communicate(timeout=120)
    finally:
        for p in (sched, worker):
            p.kill()
            p.wait()
    assert bench.returncode == exitcodes.EXIT_UNAVAILABLE, err
    assert "unreachable cluster" in err and address in err
    rows = runner.read_summary(out / "summary.csv")
    assert rows and all(r["error"] == "" for r in rows)  # no in-flight run recorded as failed
