"""The MO track of `qcar bench`: config, seeds, files, resume, report; `qcar front`."""

import csv
import json
import pickle
import tomllib

import numpy as np
import pytest

from experiments.config.mo import mo_config_from_dict
from experiments.tracks.mo import plan_mo_runs, read_mo_trace
from experiments.infra.seeds import run_seed
from qcar_gym.cli import main

CONFIG = """
[experiment]
track = "mo"
budget = 60
seeds = 2
master_seed = 7
out = "{out}"

[[fronts]]
problem = "paper"
pair = ["HA", "SD"]

[[methods]]
name = "nsga2-small"
method = "nsga2"
[methods.options]
pop_size = 12

[[methods]]
name = "random"
"""


@pytest.fixture(scope="module")
def mo_sweep(tmp_path_factory):
    """CONFIG run once in-process (--jobs 1): its folder, config file, exit status and the traces as first written
    (test_mo_bench_runs_resumes_and_reports goes on in that folder; the pool test compares with the traces)."""
    tmp = tmp_path_factory.mktemp("mo")
    out, cfg = tmp / "mo", tmp / "mo.toml"
    cfg.write_text(CONFIG.format(out=out))
    status = main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress"])
    traces = {p.relative_to(out): read_mo_trace(p) for p in sorted((out / "runs").rglob("*.npz"))}
    return out, cfg, status, traces


def test_mo_bench_runs_resumes_and_reports(mo_sweep, capsys):
    out, cfg, status, _ = mo_sweep
    assert status == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert len(rows) == 4 and all(r["nfev"] == "60" and not r["error"] for r in rows)
    for r in rows:  # seeds from the single-objective runner's derivation
        assert int(r["seed"]) == run_seed(7, "paper-HA-SD", r["method"], int(r["seed_index"]))
        tr = read_mo_trace(out / "runs" / "paper-HA-SD" / r["method"] / f"seed-{int(r['seed_index']):03d}.npz")
        assert tr["X"].shape == (60, 4) and tr["F"].shape == (60, 2)
    report = (out / "report.md").read_text()
    assert "| nsga2-small | 2 |" in report and "| random | 2 |" in report
    assert (out / "paper-HA-SD.png").stat().st_size > 1000
    capsys.readouterr()
    # rerun: every run is reused
    stamp = (out / "runs/paper-HA-SD/random/seed-000.json").stat().st_mtime_ns
    assert main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress", "--no-figures"]) == 0
    assert "4 already finished, 0 run now" in capsys.readouterr().out
    assert (out / "runs/paper-HA-SD/random/seed-000.json").stat().st_mtime_ns == stamp
    # a changed budget changes every run's definition: rerun, not reused
    assert main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress", "--budget", "30",
                 "--optimizers", "random", "--no-figures"]) == 0
    assert "0 already finished, 2 run now" in capsys.readouterr().out
    (out / "paper-HA-SD.png").unlink()
    assert main(["report", str(out), "--no-figures"]) == 0
    assert not (out / "paper-HA-SD.png").exists() and "paper-HA-SD.png" not in (out / "report.md").read_text()


def test_mo_config_errors(tmp_path, capsys):
    bad = CONFIG.format(out=tmp_path).replace('pop_size = 12', 'pop_size = 12\n[[methods]]\nname = "nsga3"')
    cfg = tmp_path / "bad.toml"
    cfg.write_text(bad)
    assert main(["bench", "--config", str(cfg), "--jobs", "1"]) == 64
    assert "nsga3" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown key"):
        mo_config_from_dict({"experiment": {"track": "mo", "budgets": 3}})
    with pytest.raises(ValueError, match="pair"):
        mo_config_from_dict({"experiment": {"track": "mo"}, "fronts": [{"pair": ["HA"]}],
                             "methods": [{"name": "random"}]})


def test_packaged_mo_config_parses():
    import pathlib

    import experiments

    path = pathlib.Path(experiments.__file__).parent / "configs" / "mo.toml"
    config = mo_config_from_dict(tomllib.loads(path.read_text()))
    assert [f.pair for f in config.fronts] == [("HA", "SD"), ("HA", "TD"), ("CF", "HA")]
    assert len(plan_mo_runs(config)) == 3 * 4 * config.seeds


@pytest.mark.slow
def test_qcar_front_command(tmp_path):
    out = tmp_path / "front.json"
    assert main(["front", "--problem", "paper", "--pair", "HA,SD", "--n-eps", "4", "--coverage", "0.05", "--out", str(out),
                 "--no-progress"]) == 0
    data = json.loads(out.read_text())
    F = np.array(data["F"])
    assert data["pair"] == ["HA", "SD"] and F.shape[1] == 2 and F.shape[0] >= 4
    import qcar_gym

    prob = qcar_gym.make_problem("paper")
    assert F[:, 0].min() == pytest.approx(prob.reference("HA").fun, rel=1e-9)
    assert F[:, 1].min() == pytest.approx(prob.reference("SD").fun, rel=1e-9)


def test_mo_runs_cross_a_process_boundary_unchanged(mo_sweep, tmp_path):
    """What --jobs 2 adds: each run goes pickled to a spawned worker that runs execute_mo_run by name and writes
    the run's files. Here in this process, each unpickled run writes the in-process sweep's trace (the spawned pool
    itself: the slow test below)."""
    from experiments.tracks.mo import execute_mo_run

    out, cfg, status, traces = mo_sweep
    assert status == 0 and pickle.loads(pickle.dumps(execute_mo_run)) is execute_mo_run
    config = mo_config_from_dict(tomllib.loads(cfg.read_text()))
    runs = plan_mo_runs(config)
    assert len(runs) == 4
    for run in runs:
        copy = pickle.loads(pickle.dumps(run))
        assert copy == run
        row = execute_mo_run(copy, tmp_path)
        assert row["error"] is None
    crossed = {p.relative_to(tmp_path): read_mo_trace(p) for p in sorted((tmp_path / "runs").rglob("*.npz"))}
    assert crossed.keys() == traces.keys()
    for key, tr in traces.items():
        np.testing.assert_array_equal(tr["X"], crossed[key]["X"])
        np.testing.assert_array_equal(tr["F"], crossed[key]["F"])


@pytest.mark.slow  # ~1.8 CPU-s, nearly all the two spawned workers' start (default cover: the test above)
def test_mo_bench_in_a_process_pool_matches_in_process(mo_sweep, tmp_path):
    # --jobs 2 runs the same runs in spawned workers: identical traces (seeded), one row each. Random search only
    # (its two seeds, one per worker): each spawned worker that runs NSGA-II imports pymoo, 0.5 s CPU, and the pool
    # code is the same for every method.
    out = tmp_path / "mo2"
    cfg = tmp_path / "mo2.toml"
    text = CONFIG.format(out=out)
    nsga2 = text[text.index('[[methods]]\nname = "nsga2-small"'):text.index('[[methods]]\nname = "random"')]
    cfg.write_text(text.replace(nsga2, ""))
    assert main(["bench", "--config", str(cfg), "--jobs", "2", "--no-progress", "--no-figures"]) == 0
    assert mo_sweep[2] == 0
    pool = {p.relative_to(out): read_mo_trace(p) for p in sorted((out / "runs").rglob("*.npz"))}
    in_process = {k: v for k, v in mo_sweep[3].items() if k.parts[-2] == "random"}
    assert in_process.keys() == pool.keys() and len(pool) == 2
    for key, tr in in_process.items():
        np.testing.assert_array_equal(tr["X"], pool[key]["X"])
        np.testing.assert_array_equal(tr["F"], pool[key]["F"])
    assert [r["method"] for r in csv.DictReader((out / "summary.csv").open())] == ["random", "random"]


RIDE = CONFIG.replace('problem = "paper"\npair = ["HA", "SD"]', 'problem = "ride"\npair = ["AW_seat", "SD_rms"]')


def test_constrained_front_needs_methods_that_handle_constraints(tmp_path, capsys):
    cfg = tmp_path / "mo.toml"
    cfg.write_text(RIDE.format(out=tmp_path / "out") + '\n[[methods]]\nname = "comocma"\n')
    assert main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress"]) == 64
    assert "comocma" in capsys.readouterr().err


def test_constrained_front_records_violation_and_scores_only_feasible_designs(tmp_path):
    import qcar_gym
    from experiments.report.mo import indicator_curves, normalise
    from qcar_gym.problems.fronts import reference_front

    out = tmp_path / "out"
    cfg = tmp_path / "mo.toml"
    cfg.write_text(RIDE.format(out=out))
    assert main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress", "--no-figures"]) == 0
    ride = qcar_gym.make_problem("ride")
    g = ride.constraint_function()
    traces = [read_mo_trace(p) for p in sorted((out / "runs").rglob("*.npz"))]
    assert len(traces) == 4
    for tr in traces:  # the recorded violation is the problem's own, recomputed from the designs
        np.testing.assert_allclose(tr["violation"], np.maximum(g(tr["X"]), 0.0).sum(axis=1), rtol=0, atol=0)
    assert any((tr["violation"] > 0).any() for tr in traces)  # the runs did meet infeasible designs
    # scoring: an infeasible design that dominates the whole front must not count
    front = reference_front(ride, ("AW_seat", "SD_rms"))
    fZ = normalise(front.F, front.ideal, front.nadir)
    F = np.vstack([front.F[::10], front.ideal * 0.5])  # the last row beats everything but is infeasible
    ok = np.r_[np.ones(F.shape[0] - 1, bool), False]
    hv_ok, _ = indicator_curves(F, fZ, front.ideal, front.nadir, np.array([F.shape[0]]), ok)
    hv_front, _ = indicator_curves(F[:-1], fZ, front.ideal, front.nadir, np.array([F.shape[0] - 1]))
    hv_all, _ = indicator_curves(F, fZ, front.ideal, front.nadir, np.array([F.shape[0]]))
    assert hv_ok[0] == hv_front[0] < 1.0 < hv_all[0]
    hv0, igd0 = indicator_curves(F[-1:], fZ, front.ideal, front.nadir, np.array([1]), np.array([False]))
    assert hv0[0] == 0.0 and igd0[0] == np.inf  # nothing feasible yet
