"""The single-objective sweep end to end (experiments/tracks/single.py on the shared infrastructure): seeds, files,
resume, failures, the pool, Dask, the report."""

from __future__ import annotations

import csv
import json
import math
import pathlib

import numpy as np
import pytest

from experiments import cli
from experiments import config as cfg
from experiments.infra.seeds import run_seed, stable_int
from experiments.report import stats
from experiments.report.single import write_report
from experiments.tracks.single import SingleTrack
from qcar_gym.cli import main as qcar_main
from tests.support import sweep as runner

TINY = """
[experiment]
name = "tiny"
budget = 60
seeds = 2
master_seed = 11
out = "{out}"

[[problems]]
objective = "mixed"

[[problems]]
objective = "HA"

[[optimizers]]
name = "random"

[[optimizers]]
name = "cmaes"
"""

FAILING = """
[[optimizers]]
name = "broken"        # registered by the broken_method fixture: every run raises ValueError inside minimize
method = "broken"
"""


@pytest.fixture
def broken_method(monkeypatch):
    """A registered method (valid options, so the config loads) whose every run raises inside ``minimize``."""
    from optimizers import registry
    from optimizers.base import Optimizer

    class Broken(Optimizer):
        name = "broken"

        def run(self, objective):
            objective(self.bounds[:, :1].T)  # one real evaluation, then the method's own error
            raise ValueError("no_such_option: the method failed mid-run")

    monkeypatch.setitem(registry._REGISTRY, "broken", Broken)
    return Broken


def _write(tmp_path: pathlib.Path, text: str, out: pathlib.Path) -> pathlib.Path:
    path = tmp_path / "cfg.toml"
    path.write_text(text.format(out=out.as_posix()))
    return path


def _rows(out: pathlib.Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _without_wall(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """The tiny config run once end to end through the ``qcar`` command (in-process), report without figures
    (``qcar report`` drawing every figure of a sweep: tests/test_report_stats.py)."""
    tmp = tmp_path_factory.mktemp("tiny")
    out = tmp / "out"
    path = _write(tmp, TINY, out)
    status = qcar_main(["bench", "--config", str(path), "--no-progress", "--jobs", "1", "--no-figures"])
    return path, out, status


# Seeds ------------------------------------------------------------------------------------------------------------
def test_seeds_are_keyed_by_labels_not_positions():
    a = cfg.config_from_dict({"experiment": {"seeds": 3}, "problems": [{"objective": "HA"}],
                              "optimizers": [{"name": "random"}, {"name": "de"}]})
    b = a.replace(optimizers=(cfg.OptimizerSpec("cmaes", "cmaes"),) + a.optimizers, seeds=4)
    seeds_a = {(r.optimizer.name, r.seed_index): r.seed for r in runner.plan_runs(a)}
    seeds_b = {(r.optimizer.name, r.seed_index): r.seed for r in runner.plan_runs(b)}
    assert all(seeds_b[k] == v for k, v in seeds_a.items())
    assert len(set(seeds_b.values())) == len(seeds_b)  # all distinct
    # the documented derivation, recomputed independently of run_seed's code path
    ss = np.random.SeedSequence(a.master_seed, spawn_key=(stable_int("HA"), stable_int("de"), 2))
    assert seeds_a[("de", 2)] == int(ss.generate_state(1, dtype=np.uint64)[0]) >> 1
    assert run_seed(a.master_seed + 1, "HA", "de", 2) != seeds_a[("de", 2)]


# End to end -------------------------------------------------------------------------------------------------------
def test_tiny_sweep_writes_summary_traces_metadata_and_report(tiny_sweep):
    path, out, status = tiny_sweep
    assert status == 0
    rows = _rows(out)
    assert len(rows) == 2 * 2 * 2
    assert list(rows[0]) == list(runner.SUMMARY_COLUMNS)
    import qcar_gym

    for r in rows:
        assert r["error"] == "" and int(r["nfev"]) == 60
        prob = qcar_gym.make_problem("paper")
        x = runner.design(r)
        # best f agrees with an independent evaluation of the saved best design
        assert float(r["best_f"]) == pytest.approx(float(prob.objective(r["objective"])(x)[0]), rel=1e-12)
        f_ref = prob.reference(r["objective"]).fun
        assert float(r["gap"]) == pytest.approx((float(r["best_f"]) - f_ref) / abs(f_ref), rel=1e-12)
        tr = runner.read_trace(out / "runs" / r["problem"] / r["optimizer"] / f"seed-{int(r['seed_index']):03d}.npz")
        assert tr["X"].shape == (60, 4) and list(tr["index"]) == list(range(1, 61))
        np.testing.assert_allclose(tr["f"], prob.objective(r["objective"])(tr["X"]), rtol=1e-12)
        np.testing.assert_array_equal(tr["best"], np.minimum.accumulate(tr["f"]))
        assert tr["best"][-1] == float(r["best_f"])
    assert (out / "config.toml").read_text() == path.read_text()
    env = json.loads((out / "environment.json").read_text())
    assert env["packages"]["numpy"] == np.__version__ and env["cpu_count"] >= 1
    text = (out / "report.md").read_text()
    for heading in ("Table 1", "Fixed-budget", "ERT", "Rank-sum", "Wall time", "Aggregate over problems"):
        assert heading in text
    # --no-figures: no figure drawn or linked (figures: tests/test_report_stats.py)
    assert not list(out.glob("*.png")) and ".png" not in text
    assert "| Classic lower | classic | 2500 | 131.59 | 16000 | 980 |" in text
    assert all(r["kind"] == "paper" for r in rows)


def test_resume_skips_finished_and_completes_identically(tiny_sweep, tmp_path):
    _, out, _ = tiny_sweep
    import shutil

    work = tmp_path / "out"
    shutil.copytree(out, work)
    before = _rows(work)
    victims = sorted((work / "runs").rglob("seed-001.json"))[:3]
    kept = work / "runs" / "mixed" / "random" / "seed-000.json"
    kept_text = kept.read_text()
    for v in victims:
        v.unlink()
    (victims[0].with_suffix(".npz")).unlink()
    config = cfg.read_saved_config(work).replace(out=str(work))
    res = runner.run_sweep(config, progress=False)
    assert (res.n_runs, res.n_skipped, res.n_ran, res.n_failed) == (8, 5, 3, 0)
    assert kept.read_text() == kept_text  # untouched: not rerun
    assert _without_wall(_rows(work)) == _without_wall(before)


def test_same_master_seed_same_summary(tiny_sweep, tmp_path):
    _, out, _ = tiny_sweep
    config = cfg.read_saved_config(out).replace(out=str(tmp_path / "again"))
    runner.run_sweep(config, progress=False)
    assert _without_wall(_rows(tmp_path / "again")) == _without_wall(_rows(out))
    # another master seed: other seeds (one run of it is enough to see its row's seed change)
    other = cfg.with_overrides(config.replace(master_seed=config.master_seed + 1), optimizers=["random"],
                               objectives=["mixed"], seeds=1, out=str(tmp_path / "other"))
    runner.run_sweep(other, progress=False)
    (row,) = _rows(tmp_path / "other")
    (same_run,) = [r for r in _rows(out) if (r["problem"], r["optimizer"], r["seed_index"]) == ("mixed", "random", "0")]
    assert row["seed"] != same_run["seed"] and row["best_f"] != same_run["best_f"]


def test_failing_optimiser_is_recorded_not_fatal(tmp_path, broken_method):
    out = tmp_path / "out"
    path = _write(tmp_path, TINY.replace('[[problems]]\nobjective = "HA"\n', "") + FAILING, out)
    status = qcar_main(["bench", "--config", str(path), "--no-progress", "--jobs", "1", "--seeds", "2",
                        "--optimizers", "random,broken", "--no-figures"])
    assert status == 2  # two failed runs
    rows = _rows(out)
    assert [r["optimizer"] for r in rows] == ["random", "random", "broken", "broken"]
    assert all(r["error"] == "" for r in rows[:2])
    for r in rows[2:]:
        assert r["error"].startswith("ValueError") and "no_such_option" in r["error"] and r["nfev"] == ""
    rec = json.loads((out / "runs" / "mixed" / "broken" / "seed-000.json").read_text())
    assert "Traceback" in rec["traceback"] and "no_such_option" in rec["traceback"]
    text = (out / "report.md").read_text()
    assert "## Failed runs" in text and "2 failed run(s) of this problem are not in the statistics" in text
    # failed runs are retried on rerun, finished ones are not
    config = cfg.read_saved_config(out)
    res = runner.run_sweep(config, progress=False)
    assert (res.n_skipped, res.n_ran, res.n_failed, res.exit_status) == (2, 2, 2, 2)


def test_exit_status_is_capped():
    r = runner.SweepResult(out_dir=pathlib.Path("."), n_runs=500, n_skipped=0, n_ran=500, n_failed=321, wall_s=1.0)
    assert r.exit_status == runner.MAX_EXIT_STATUS == 63


@pytest.mark.slow
def test_process_pool_matches_in_process(tiny_sweep, tmp_path):
    """(In the default suite test_a_dead_worker_fails_only_its_own_run compares the random-search row of a
    --jobs 2 sweep, run beside a worker that died, with the in-process one; this one has every run of the tiny
    config, CMA-ES included, on a healthy pool.)"""
    _, out, _ = tiny_sweep
    config = cfg.read_saved_config(out).replace(out=str(tmp_path / "pool"))
    res = runner.run_sweep(config, jobs=2, progress=False)
    assert res.n_failed == 0
    assert _without_wall(_rows(tmp_path / "pool")) == _without_wall(_rows(out))


def test_dask_local_cluster_matches_in_process(tiny_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, out, _ = tiny_sweep
    config = cfg.read_saved_config(out).replace(out=str(tmp_path / "dask"))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("inproc://")  # no network
        res = runner.run_sweep(config, scheduler=cluster.scheduler_address, progress=False)
    assert (res.n_ran, res.n_failed) == (8, 0)
    assert _without_wall(_rows(tmp_path / "dask")) == _without_wall(_rows(out))


@pytest.mark.slow
def test_dask_tcp_cluster_with_threads_and_rl_matches_in_process(tmp_path):
    """Worker processes on a loopback tcp scheduler, two threads each, RL included: the in-process results."""
    distributed = pytest.importorskip("distributed")
    text = TINY.replace('[[optimizers]]\nname = "cmaes"', '[[optimizers]]\nname = "rl"')
    config = cfg.load_config(_write(tmp_path, text, tmp_path / "local"))[0]
    runner.run_sweep(config, progress=False)
    remote = config.replace(out=str(tmp_path / "dask"))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = runner.run_sweep(remote, scheduler=cluster.scheduler_address, progress=False)
    assert (res.n_ran, res.n_failed) == (8, 0)
    assert _without_wall(_rows(tmp_path / "dask")) == _without_wall(_rows(tmp_path / "local"))


# Report statistics ------------------------------------------------------------------------------------------------
def test_ert_and_first_hits_on_hand_made_traces():
    gaps = np.array([[1.0, 0.5, 0.05, 0.05], [1.0, 1.0, 1.0, 1.0], [0.08, 0.01, 0.01, 0.01]])
    nfev = np.array([4, 3, 4])  # the second run stopped after 3 evaluations (held afterwards)
    np.testing.assert_array_equal(stats.first_hits(gaps, 0.1), [3, 0, 1])
    e, n = stats.ert(gaps, nfev, 0.1)
    assert n == 2 and e == pytest.approx((3 + 3 + 1) / 2)
    e, n = stats.ert(gaps, nfev, 1e-3)
    assert n == 0 and math.isinf(e)


def test_ecdf_counts_run_target_pairs():
    gaps = np.array([[10.0, 1e-3], [1e-9, 1e-9]])
    targets = np.array([1e-8, 1e-2, 1.0])
    np.testing.assert_allclose(stats.ecdf(gaps, targets), [(0 + 3) / 6, (2 + 3) / 6])


def test_rank_sum_separates_and_ties():
    a = np.arange(10.0)
    assert stats.rank_sum(a, a + 100.0) < 1e-3
    assert stats.rank_sum(a, a[::-1]) == pytest.approx(1.0)


def test_fixed_budgets():
    assert stats.budgets_for(2000) == [50, 100, 200, 500, 1000, 2000]
    assert stats.budgets_for(300) == [50, 100, 200, 300]
    assert stats.budgets_for(20) == [20]


def test_report_command_rewrites_report(tiny_sweep, capsys):
    _, out, _ = tiny_sweep
    (out / "report.md").unlink()
    assert qcar_main(["report", str(out), "--no-figures"]) == 0  # the tables; figures: test_report_stats.py
    text = (out / "report.md").read_text()
    assert "Fixed-budget" in text and ".png" not in text
    assert qcar_main(["report", str(out / "nowhere")]) == 64  # EX_USAGE
    assert "no config.json" in capsys.readouterr().err


def test_cli_registers_bench_and_report():
    import argparse

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bench", "--jobs", "2", "--optimizers", "a,b", "--objectives", "HA", "--seeds", "3",
                              "--budget", "10", "--scheduler", "tcp://h:1", "--out", "o"])
    assert (args.jobs, args.optimizers, args.objectives, args.seeds, args.budget) == (2, ["a", "b"], ["HA"], 3, 10)
    assert args.func is cli.cmd_bench
    with pytest.raises(SystemExit):
        parser.parse_args(["bench", "--jobs", "0"])


def test_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        status = qcar_main(["bench", "--scheduler", "tcp://127.0.0.1:1", "--optimizers", "random", "--objectives",
                            "mixed", "--seeds", "1", "--budget", "5", "--out", str(tmp_path / "o"), "--no-progress"])
    assert status == 69  # EX_UNAVAILABLE, not a count of failed runs
    assert "cannot reach the Dask scheduler 'tcp://127.0.0.1:1'" in capsys.readouterr().err


def _dead_worker_sweep(tiny_sweep, tmp_path, monkeypatch, seeds: int) -> None:
    """The tiny config's random-search runs (seeds keyed by labels: the tiny sweep's ones) on 2 spawned workers,
    the worker of the (mixed, random, seed 0) run dying: that run alone fails; every other run, in the pool or on
    a fresh worker that took the dead one's place, gives the in-process row. Random search only: importing cma
    costs each spawned worker 1.5 s CPU."""
    from tests.support.workers import VICTIM_ENV, single_or_die  # pickled by name: workers import that light module

    config = cfg.load_config(_write(tmp_path, TINY, tmp_path / "out"))[0]
    config = cfg.with_overrides(config, optimizers=["random"], seeds=seeds)
    monkeypatch.setattr(SingleTrack, "execute", staticmethod(single_or_die))
    monkeypatch.setenv(VICTIM_ENV, "mixed/random/seed-000")
    res = runner.run_sweep(config, jobs=2, progress=False)
    rows = _rows(tmp_path / "out")
    failed = [r for r in rows if r["error"]]
    assert res.n_failed == 1 and len(failed) == 1
    assert (failed[0]["optimizer"], failed[0]["seed_index"], failed[0]["problem"]) == ("random", "0", "mixed")
    assert "BrokenProcessPool" in failed[0]["error"]
    assert all(r["best_f"] for r in rows if not r["error"]) and len(rows) == 2 * seeds
    key = ("problem", "optimizer", "seed_index")
    in_process = {tuple(r[k] for k in key): r for r in _without_wall(_rows(tiny_sweep[1]))}
    ok = [r for r in _without_wall(rows) if not r["error"]]
    assert len(ok) == 2 * seeds - 1 and all(r == in_process[tuple(r[k] for k in key)] for r in ok)


def test_a_dead_worker_fails_only_its_own_run(tiny_sweep, tmp_path, monkeypatch):
    """Two runs on two workers (the least that takes the pool): the dead worker's run fails, the other one is
    the in-process run. A fresh worker replacing the dead one for queued runs: the slow variant below."""
    _dead_worker_sweep(tiny_sweep, tmp_path, monkeypatch, seeds=1)


@pytest.mark.slow
def test_a_dead_workers_place_is_taken_by_a_fresh_one(tiny_sweep, tmp_path, monkeypatch):
    """Four runs on two workers, the first one's worker dying while runs are queued: a third worker takes its
    place (the default suite's test_a_dead_worker_fails_only_its_own_run covers a death in the same pool code with
    nothing queued)."""
    _dead_worker_sweep(tiny_sweep, tmp_path, monkeypatch, seeds=2)


OVERRIDDEN = """
[experiment]
budget = 30
seeds = 1
master_seed = 5
out = "{out}"

[[problems]]
objective = "SD"
[problems.overrides]
m = 80.0

[[optimizers]]
name = "random"
"""


def test_references_off_the_package_cache_are_solved_once_and_shared(tmp_path, monkeypatch):
    import qcar_gym
    from qcar_gym.problems import store
    from qcar_gym.problems.paper.problem import PaperProblem

    # This checks where an off-cache optimum is kept and who reads it, not the solver (tests/problems checks
    # that): the solver is replaced by a counted stand-in that "solves" each objective at the classic lower design
    # (1 evaluation instead of ~1.5 CPU-s of grid and polishing). Its results go to a memo of this test only (set
    # back afterwards), so no later test sees them.
    from qcar_gym.references.solver import ReferenceResult

    monkeypatch.setattr(store, "_SOLVED", {})
    solves = []

    def stand_in(self, names, **kwargs):
        solves.append((self.fingerprint(), tuple(names)))
        x = self.classic["lower"]
        return {k: ReferenceResult(x=x, fun=float(self.objective(k)(x)[0]), nfev=1) for k in names}

    monkeypatch.setattr(PaperProblem, "solve_references", stand_in)
    out = tmp_path / "out"
    config = cfg.load_config(_write(tmp_path, OVERRIDDEN, out))[0]
    runner.run_sweep(config, progress=False)
    saved = json.loads((out / runner.REFERENCES_FILE).read_text())
    prob = qcar_gym.make_problem("paper", m=80.0)
    assert len(solves) == 1 and solves[0][0] == prob.fingerprint() and "SD" in solves[0][1]  # solved once
    # the file holds the optimum this process solved for this problem (memoised by fingerprint, a hash of the
    # parameters: an entry of another problem would not be found under it) and the objective at its design
    sd = saved[prob.fingerprint()]["SD"]
    assert sd["fun"] == pytest.approx(prob.reference("SD").fun, rel=1e-12)
    assert sd["fun"] == pytest.approx(float(prob.objective("SD")(np.array(sd["x"]))[0]), rel=1e-12)
    # A fresh process (a worker) knows nothing and must not solve again: it reads references.json.
    monkeypatch.setattr(store, "_SOLVED", {})

    def no_solving(self, name, **kwargs):
        raise AssertionError(f"reference of {name!r} solved again")

    monkeypatch.setattr(PaperProblem, "_solve_reference", no_solving)
    solves.clear()
    row = runner.execute_run(runner.plan_runs(config)[0], out)
    assert row["error"] is None and row["f_ref"] == saved[prob.fingerprint()]["SD"]["fun"]
    assert solves == []  # nothing solved through solve_references either
    # and so does the report (tables only: figures are tested elsewhere): its reference row is the saved optimum
    text = write_report(out, figures=False).read_text()
    assert f"| SD | reference optimum | {sd['x'][0]:.6g} | {sd['x'][1]:.6g} |" in text


def test_report_table1_gives_metric_units(tiny_sweep):
    """Units derived from the definitions: HA = 1/2 int a^2 dt [(m/s^2)^2 s], SD = 1/2 int z^2 dt [m^2 s],
    VDV = (int a^4 dt)^(1/4) [(m^4 s^-8 s)^(1/4)]; CF and J_mixed are ratios (unit 1, as every dimensionless
    quantity of the package)."""
    _, out, _ = tiny_sweep
    header = next(line for line in (out / "report.md").read_text().splitlines() if line.startswith("| row |"))
    for cell in ("k_c [N/m]", "HA [m²/s³]", "CF [1]", "SD [m²·s]", "TD [m²·s]", "SMA [m²/s³]", "VDV [m/s^1.75]",
                 "J_mixed [1]"):
        assert f"| {cell} |" in header or header.endswith(f"| {cell} |")
