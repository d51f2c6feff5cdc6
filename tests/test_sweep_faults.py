"""``qcar bench`` / ``qcar report`` under injected faults: I/O errors, damaged files, bad config types, the
output lock, SIGTERM and kill -9 of the sweep, a lost or empty Dask cluster, and the progress order.

Fault tests that need a real process tree run ``python -m qcar_gym.cli`` in a subprocess with a timeout; the
rest call :func:`qcar_gym.cli.main` in-process on tiny sweeps (``random``, budget 20, 2 seeds).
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
from experiments import runner
from qcar_gym.utils import exitcodes
from qcar_gym.cli import main as qcar_main

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = ["--optimizers", "random", "--objectives", "mixed", "--seeds", "2", "--budget", "20", "--no-progress",
        "--jobs", "1", "--no-figures"]  # figures are tested in test_experiments; here the faults


def _bench(out: pathlib.Path, *extra: str) -> int:
    return qcar_main(["bench", *TINY, "--out", str(out), *extra])


@pytest.fixture(scope="module")
def _tiny_master(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("tiny") / "out"
    assert _bench(out) == 0
    return out


@pytest.fixture
def tiny(_tiny_master, tmp_path) -> pathlib.Path:
    """A copy of a finished tiny sweep (random, budget 20, 2 seeds) with its report."""
    import shutil

    return pathlib.Path(shutil.copytree(_tiny_master, tmp_path / "out"))


def _resume(out: pathlib.Path) -> runner.SweepResult:
    """Rerun a sweep in its folder (no report: the figures cost a second each)."""
    return runner.run_sweep(cfg.read_saved_config(out).replace(out=str(out)), progress=False)


def _files(out: pathlib.Path, k: int) -> tuple[pathlib.Path, pathlib.Path]:
    base = out / "runs" / "mixed" / "random" / f"seed-{k:03d}"
    return base.with_suffix(".json"), base.with_suffix(".npz")


def _is_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


# Exit codes and the import structure -----------------------------------------------------------------------------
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


# Local I/O errors: the path, exit 74 -------------------------------------------------------------------------------
def test_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert _bench(f) == exitcodes.EXIT_IOERR
    err = capsys.readouterr().err
    assert str(f) in err and "Dask" not in err


def test_a_folder_where_a_run_file_should_be(tmp_path, capsys):
    out = tmp_path / "out"
    _files(out, 0)[0].mkdir(parents=True)
    assert _bench(out) == exitcodes.EXIT_IOERR
    assert str(_files(out, 0)[0]) in capsys.readouterr().err


@pytest.mark.skipif(_is_root(), reason="root writes into read-only folders")
def test_read_only_folders(tmp_path, capsys, tiny):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert _bench(ro / "out") == exitcodes.EXIT_IOERR
        assert str(ro / "out") in capsys.readouterr().err
        tiny.chmod(0o555)
        assert qcar_main(["report", str(tiny)]) == exitcodes.EXIT_IOERR
        assert str(tiny) in capsys.readouterr().err
    finally:
        ro.chmod(0o755)
        tiny.chmod(0o755)


def test_report_that_cannot_be_written_names_the_path(tiny, capsys, monkeypatch):
    """The report's write failing as on a read-only folder (also checked for real above, when not root)."""
    from experiments import report

    def denied(path, text):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(report, "atomic_write_text", denied)
    assert qcar_main(["report", str(tiny), "--no-figures"]) == exitcodes.EXIT_IOERR
    assert str(tiny / "report.md") in capsys.readouterr().err


def test_reproduce_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert qcar_main(["reproduce", "--out", str(f)]) == exitcodes.EXIT_IOERR
    assert str(f) in capsys.readouterr().err


# Damaged files: rerun by bench, named by report ------------------------------------------------------------------
@pytest.mark.parametrize("damage", ["empty", "truncated", "short", "no-X"])
def test_a_damaged_trace_is_not_finished_and_is_rerun(tiny, capsys, damage):
    json_path, npz_path = _files(tiny, 1)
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
    run = runner.plan_runs(cfg.read_saved_config(tiny))[1]
    assert not runner.is_finished(run, tiny)
    capsys.readouterr()
    assert qcar_main(["report", str(tiny)]) == exitcodes.EXIT_USAGE
    assert str(npz_path) in capsys.readouterr().err
    assert _resume(tiny).n_ran == 1
    assert str(npz_path) in capsys.readouterr().err  # said why it runs again
    assert runner.is_finished(run, tiny)
    assert runner.read_trace(npz_path, nfev=nfev)["f"].shape == (nfev,)
    assert npz_path.read_bytes() == good  # the same run again: the same trace


@pytest.mark.parametrize("content", [b"\x89PNG\x00\xff\xfe", b"[]", b'{"fingerprint": "abc"}', b"{}"])
def test_a_damaged_run_record_is_named(tiny, capsys, content):
    json_path, _ = _files(tiny, 0)
    json_path.write_bytes(content)
    with pytest.raises(ValueError, match=str(json_path)):
        runner.read_result(json_path)
    capsys.readouterr()
    assert qcar_main(["report", str(tiny)]) == exitcodes.EXIT_USAGE
    assert str(json_path) in capsys.readouterr().err
    assert _resume(tiny).n_ran == 1  # the sweep runs it again
    assert runner.read_result(json_path)["row"]["error"] is None


@pytest.mark.parametrize("content", [b"\x00\xff binary", b"[1, 2]", b'{"x": 3}'])
def test_a_damaged_references_file_is_named(tiny, capsys, content):
    (tiny / runner.REFERENCES_FILE).write_bytes(content)
    _files(tiny, 0)[0].unlink()  # one run to do, so that the references are read
    assert _bench(tiny) == exitcodes.EXIT_USAGE
    assert str(tiny / runner.REFERENCES_FILE) in capsys.readouterr().err


def test_a_binary_config_is_named(tmp_path, capsys):
    path = tmp_path / "cfg.toml"
    path.write_bytes(b"\x00\x9f\x92\x96 binary")
    assert qcar_main(["bench", "--config", str(path), "--out", str(tmp_path / "o")]) == exitcodes.EXIT_USAGE
    assert str(path) in capsys.readouterr().err


# Config values of the wrong type ----------------------------------------------------------------------------------
_P = {"objective": "HA"}
_O = [{"name": "random"}]


@pytest.mark.parametrize("problem, field", [
    ({"objective": ["mixed"]}, "problems[0].objective"),
    ({**_P, "overrides": {"bounds": {"a": 1}}}, "problems[0].overrides.bounds"),
    ({**_P, "overrides": {"bounds": [["2500", "20000"]] * 4}}, "problems[0].overrides.bounds"),
    ({**_P, "overrides": {"bounds": [[2500 + 1j, 20000]] * 4}}, "problems[0].overrides.bounds"),
    ({**_P, "overrides": {"bounds": [[True, 20000]] * 4}}, "problems[0].overrides.bounds"),
    ({**_P, "overrides": {"m": "80"}}, "problems[0].overrides.m"),
    ({**_P, "road": "iso8608", "road_kwargs": {"n_waves": 400.0}}, "problems[0].road_kwargs.n_waves"),
    ({**_P, "road": "iso8608", "road_kwargs": {"n_waves": float("inf")}}, "problems[0].road_kwargs.n_waves"),
    ({**_P, "road": "iso8608", "road_kwargs": {"seed": True}}, "problems[0].road_kwargs.seed"),
])
def test_config_values_of_the_wrong_type_name_the_field(problem, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        cfg.config_from_dict({"problems": [problem], "optimizers": _O})


def test_well_typed_values_still_load():
    box = [[2500, 20000], [131.59, 1649.3], [8000, 24000], [490, 1470]]  # ints and floats both fine
    c = cfg.config_from_dict({"problems": [{**_P, "road": "iso8608", "road_kwargs": {"n_waves": 40, "speed": 20}},
                                           {**_P, "overrides": {"m": 80, "bounds": box}}],
                              "optimizers": [{"name": "de", "options": {"mutation": [0.5, 1.0]}}]})
    assert c.problems[0].make().road.n_waves == 40 and c.problems[1].make().params.m == 80.0


@pytest.mark.parametrize("label", ["random\n", "random\nx", "\nrandom"])
def test_labels_with_newlines_are_refused(label):
    with pytest.raises(ValueError, match="optimizers\\[0\\].name"):
        cfg.config_from_dict({"problems": [_P], "optimizers": [{"name": label, "method": "random"}]})


@pytest.mark.parametrize("options, needle", [({"popsiz": 3}, "popsiz"), ({"popsize": 0}, "popsize=0")])
def test_optimiser_options_are_checked_when_the_config_loads(options, needle):
    with pytest.raises(ValueError, match=f"optimizers\\[0\\].options .*'de'.*{needle}"):
        cfg.config_from_dict({"problems": [_P], "optimizers": [{"name": "de", "options": options}]})


@pytest.mark.parametrize("toml", ['objective = ["mixed"]', 'objective = "HA"\n[problems.overrides]\nbounds = {a = 1}',
                                  'objective = "HA"\nroad = "iso8608"\n[problems.road_kwargs]\nn_waves = 400.0',
                                  'objective = "HA"\nroad = "iso8608"\n[problems.road_kwargs]\nn_waves = inf'])
def test_bad_config_types_exit_64_not_a_traceback(tmp_path, capsys, toml):
    path = tmp_path / "cfg.toml"
    path.write_text(f'[[problems]]\n{toml}\n[[optimizers]]\nname = "random"\n')
    assert qcar_main(["bench", "--config", str(path), "--out", str(tmp_path / "o")]) == exitcodes.EXIT_USAGE
    assert "problems[0]." in capsys.readouterr().err


# The output lock ---------------------------------------------------------------------------------------------------
def test_a_live_sweep_holds_the_folder(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / runner.LOCK_FILE).write_text(json.dumps({"pid": holder.pid, "host": socket.gethostname()}))
        assert _bench(out) == exitcodes.EXIT_TEMPFAIL
        err = capsys.readouterr().err
        assert f"pid {holder.pid}" in err and str(out) in err
        assert not (out / "config.json").exists()  # refused before touching anything
    finally:
        holder.kill()
        holder.wait()
    # the holder is dead now: its lock is stale and taken over; released after the sweep
    assert _bench(out) == 0
    assert not (out / runner.LOCK_FILE).exists()


@pytest.mark.parametrize("content", ["", "not json", '{"pid": "x"}'])
def test_an_unreadable_lock_is_stale(tmp_path, content):
    out = tmp_path / "out"
    out.mkdir()
    (out / runner.LOCK_FILE).write_text(content)
    with runner.output_lock(out) as path:
        assert json.loads(path.read_text()) == {"pid": os.getpid(), "host": socket.gethostname()}


# Progress order and weights ----------------------------------------------------------------------------------------
def test_runs_are_interleaved_and_weighted_by_expected_cost():
    c = cfg.config_from_dict({"experiment": {"seeds": 3, "budget": 10},
                              "problems": [{"objective": "HA"}, {"objective": "SD"}],
                              "optimizers": [{"name": "random"}, {"name": "rl"}]})
    order = runner.execution_order(runner.plan_runs(c))
    assert sorted(order, key=lambda r: r.stem) == sorted(runner.plan_runs(c), key=lambda r: r.stem)
    # every block of problems x optimisers holds each method once per problem, seed after seed
    for k in range(3):
        block = order[4 * k: 4 * k + 4]
        assert {r.seed_index for r in block} == {k}
        assert sorted((r.problem.name, r.optimizer.name) for r in block) == [
            ("HA", "random"), ("HA", "rl"), ("SD", "random"), ("SD", "rl")]
    costs = {r.optimizer.method: runner.run_cost(r) for r in order}
    assert costs["rl"] / costs["random"] == runner.EXPECTED_COST["rl"]
    assert 5 <= runner.EXPECTED_COST["rl"] <= 8  # the measured 5-8x


# Signals and dead parents (subprocesses) ---------------------------------------------------------------------------
SLOW_RUNS = ["--optimizers", "random", "--objectives", "mixed", "--seeds", "6", "--no-progress"]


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


def _start_bench(out: pathlib.Path, jobs: int, budget: int) -> subprocess.Popen:
    """``qcar bench`` in its own process group (so that a test's SIGINT reaches it and its workers only)."""
    return subprocess.Popen([sys.executable, "-m", "qcar_gym.cli", "bench", *SLOW_RUNS, "--budget", str(budget),
                             "--jobs", str(jobs), "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


@pytest.mark.skipif(not pathlib.Path("/proc/self/stat").exists(), reason="needs /proc")
# Ctrl-C (SIGINT) is slow-marked: SIGTERM goes through the same KeyboardInterrupt path after its own handler
@pytest.mark.parametrize("how", ["SIGTERM", pytest.param("Ctrl-C", marks=pytest.mark.slow)])
def test_sigterm_stops_like_ctrl_c_and_ends_the_workers(tmp_path, how):
    out = tmp_path / "out"
    proc = _start_bench(out, jobs=2, budget=500_000)  # tens of seconds per run: stopped long before its end
    try:
        # started: the lock is taken and both workers are up (two spawn workers + multiprocessing's tracker)
        assert _wait_for(lambda: (out / runner.LOCK_FILE).exists() and len(_children(proc.pid)) >= 3, 90)
        workers = _children(proc.pid)
        # (no wait for the runs to get going: a worker is ended the same way whether it still imports or runs,
        # and each second the two workers run costs 2 CPU-s)
        t0 = time.monotonic()
        if how == "SIGTERM":  # to the sweep's process only (kill PID)
            proc.send_signal(signal.SIGTERM)
        else:  # a terminal's Ctrl-C: SIGINT to the whole process group
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    expected = exitcodes.EXIT_TERMINATED if how == "SIGTERM" else exitcodes.EXIT_INTERRUPTED
    assert proc.returncode == expected, err
    assert time.monotonic() - t0 < 20  # queued runs dropped at once, running ones ended (no 6-run wait)
    assert ("SIGTERM" in err) == (how == "SIGTERM") and "rerun the same command" in err
    assert (out / "summary.csv").is_file()  # rebuilt: lists the runs finished so far
    assert not (out / runner.LOCK_FILE).exists()
    assert _wait_for(lambda: not any(_running(p) for p in workers), 10)


@pytest.mark.skipif(not pathlib.Path("/proc/self/stat").exists(), reason="needs /proc")
def test_a_worker_ends_when_its_parent_is_killed():
    """The watchdog thread of a pool worker: its parent killed with SIGKILL, the worker exits by itself."""
    code = ("import os, subprocess, sys, time\n"
            "child = subprocess.Popen([sys.executable, '-c', 'import os, time; from experiments.runner import "
            "_watch_parent; _watch_parent(os.getppid()); print(os.getpid(), flush=True); time.sleep(120)'],\n"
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
@pytest.mark.skipif(not pathlib.Path("/proc/self/stat").exists(), reason="needs /proc")
def test_kill_9_of_the_sweep_ends_its_workers_and_the_next_sweep_resumes(tmp_path):
    out = tmp_path / "out"
    proc = _start_bench(out, jobs=2, budget=20_000)
    try:
        assert _wait_for(lambda: len(list((out / "runs").rglob("*.json"))) >= 1 if (out / "runs").exists()
                         else False, 120)
        workers = _children(proc.pid)
        proc.kill()
        proc.wait(10)
        assert _wait_for(lambda: not any(_running(p) for p in workers), 10), "workers outlived the sweep"
    finally:
        proc.kill()
    assert json.loads((out / runner.LOCK_FILE).read_text())["pid"] == proc.pid  # stale lock left behind
    done = subprocess.run([sys.executable, "-m", "qcar_gym.cli", "bench", *SLOW_RUNS, "--budget", "20000",
                           "--jobs", "2", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "6 runs (" in done.stdout and "0 failed" in done.stdout


# Dask -------------------------------------------------------------------------------------------------------------
def test_dask_without_workers_says_so_and_waits(tmp_path, capsys, monkeypatch):
    distributed = pytest.importorskip("distributed")
    import threading

    monkeypatch.setattr(runner, "NO_WORKER_NOTICE_S", 0.5)
    config = cfg.with_overrides(cfg.load_config(None)[0], optimizers=["random"], objectives=["mixed"], seeds=1,
                                budget=10, out=str(tmp_path / "o"))
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        threading.Timer(1.5, lambda: cluster.scale(1)).start()
        res = runner.run_sweep(config, scheduler=cluster.scheduler_address, progress=False)
    assert (res.n_ran, res.n_failed) == (1, 0)
    assert "has no workers; waiting for one" in capsys.readouterr().err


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
        bench = subprocess.Popen([sys.executable, "-m", "qcar_gym.cli", "bench", *SLOW_RUNS, "--budget", "20000",
                                  "--scheduler", address,
                                  "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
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
