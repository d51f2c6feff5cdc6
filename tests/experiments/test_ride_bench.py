"""The constrained ride problem through the benchmark: config, runner (constraints to the optimisers, the gap of
the best FEASIBLE value against the constrained reference), summary, report (feasibility, ride table)."""

from __future__ import annotations

import csv
import json
import math
import pathlib

import numpy as np
import pytest

import qcar_gym
from experiments import config as cfg
from experiments.report import figures, single, stats
from tests.support import sweep as runner
from qcar_gym.cli import main as qcar_main

# Two ride problems (the default scenario, and a tight working space where about 4e-5 of the box is feasible, so
# that runs of 40 evaluations find no feasible design) beside one paper problem; 2 methods, 2 seeds.
RIDE = """
[experiment]
name = "tiny ride"
budget = 40
seeds = 2
master_seed = 5
out = "{out}"

[[problems]]
objective = "HA"

[[problems]]
problem = "ride"
objective = "AW_seat"
road_class = "C"
speed = 25.0

[[problems]]
problem = "ride"
name = "tight"
objective = "AW_seat"
s_max = 0.03

[[optimizers]]
name = "random"

[[optimizers]]
name = "cmaes"
"""


def _write(tmp_path: pathlib.Path, text: str, out: pathlib.Path) -> pathlib.Path:
    path = tmp_path / "cfg.toml"
    path.write_text(text.format(out=out.as_posix()))
    return path


@pytest.fixture(scope="module")
def ride_sweep(tmp_path_factory):
    """RIDE run once through ``qcar bench``, the report without figures (7 of them: 3 s CPU); the never-feasible
    problem's own figures are drawn in test_never_feasible_runs_reach_no_target_and_the_report_says_so."""
    tmp = tmp_path_factory.mktemp("ride")
    out = tmp / "out"
    status = qcar_main(["bench", "--config", str(_write(tmp, RIDE, out)), "--no-progress", "--jobs", "1",
                        "--no-figures"])
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return out, status, rows


def _trace(out, r):
    return runner.read_trace(out / "runs" / r["problem"] / r["optimizer"] / f"seed-{int(r['seed_index']):03d}.npz")


def test_ride_runs_use_the_constraints_and_the_constrained_reference(ride_sweep):
    out, status, rows = ride_sweep
    assert status == 0 and len(rows) == 3 * 2 * 2
    assert "feasible" in rows[0] and list(rows[0]) == list(runner.SUMMARY_COLUMNS)
    for r in rows:
        assert r["error"] == "" and int(r["nfev"]) == 40
        tr = _trace(out, r)
        x = runner.design(r)
        if r["kind"] == "paper":  # the paper problem: unconstrained as before
            assert r["feasible"] == "True" and float(r["violation"]) == 0.0
            assert (tr["violation"] == 0).all()
            continue
        spec = {"AW_seat": {}, "tight": {"s_max": 0.03}}[r["problem"]]
        prob = qcar_gym.make_problem("ride", **spec)
        # every evaluation's violation, recomputed independently from the saved designs
        g = np.column_stack([prob.constraints(tr["X"])[k] for k in ("rattle", "road_holding")])
        np.testing.assert_allclose(tr["violation"], np.maximum(g, 0).sum(axis=1), rtol=1e-12, atol=0)
        np.testing.assert_allclose(tr["f"], prob.evaluate(tr["X"])["AW_seat"], rtol=1e-12)
        ok = tr["violation"] == 0
        # best-so-far is the best FEASIBLE value (inf before the first feasible evaluation)
        expect = np.minimum.accumulate(np.where(ok, tr["f"], np.inf))
        np.testing.assert_array_equal(tr["best"], expect)
        f_ref = prob.reference("AW_seat").fun
        assert float(r["f_ref"]) == f_ref
        assert float(r["best_f"]) == pytest.approx(float(prob.objective("AW_seat")(x)[0]), rel=1e-12)
        viol_x = float(np.maximum(prob.constraint_function()(x), 0).sum())
        assert float(r["violation"]) == pytest.approx(viol_x, rel=1e-12, abs=0)
        if ok.any():
            assert r["feasible"] == "True" and viol_x == 0.0
            assert float(r["best_f"]) == expect[-1] >= f_ref  # no feasible design beats the reference
            assert float(r["gap"]) == pytest.approx((expect[-1] - f_ref) / abs(f_ref), rel=1e-12)
        else:  # never feasible: the row says so and has no gap
            assert r["feasible"] == "False" and r["gap"] == "" and viol_x > 0
    # the tight scenario leaves (almost) nothing feasible: such runs really occur in this sweep
    assert any(r["feasible"] == "False" for r in rows if r["problem"] == "tight")
    assert any(r["feasible"] == "True" for r in rows if r["problem"] == "AW_seat")


def test_never_feasible_runs_reach_no_target_and_the_report_says_so(ride_sweep, tmp_path):
    out, _, rows = ride_sweep
    config = cfg.read_saved_config(out)
    all_runs, failed = single.load_runs(config, out)
    assert not failed
    for name in ("AW_seat", "tight"):
        for opt, mr in all_runs[name].items():
            mine = [r for r in rows if r["problem"] == name and r["optimizer"] == opt]
            feasible = np.array([r["feasible"] == "True" for r in mine])
            np.testing.assert_array_equal(mr.feasible, feasible)
            assert np.isinf(mr.final_gap[~feasible]).all() and np.isfinite(mr.final_gap[feasible]).all()
            for t in (1e2, *stats.ERT_TARGETS):  # even the loosest target is never reached
                assert (stats.first_hits(mr.gaps, t)[~feasible] == 0).all()
            fracs = [float(np.mean(_trace(out, r)["violation"] == 0)) for r in mine]
            np.testing.assert_allclose(mr.feasible_frac, fracs)
    text = (out / "report.md").read_text()
    assert "## Table 1 (paper)" in text and "## Ride problems" in text
    assert text.count("### Feasibility") == 2  # the two ride problems, not the paper one
    assert "ISO 8608 class C at 25 m/s, s_max 0.03 m" in text
    n_tight_ok = {o: int(mr.feasible.sum()) for o, mr in all_runs["tight"].items()}
    for o, k in n_tight_ok.items():
        if k == 0:
            assert f"| tight | {o}: no feasible design in 2 runs |" in text
        assert f"| {k}/2 |" in text
    ride = qcar_gym.make_problem("ride")
    ref = ride.reference("AW_seat")
    assert f"| AW_seat | constrained reference | {ref.x[0]:.6g} | {ref.x[1]:.6g} |" in text
    # the figures of the problem whose runs found (almost) nothing feasible: drawn (inf gaps left out), not a crash
    (tight,) = [p for p in config.problems if p.name == "tight"]
    names = figures.plot_problem(tight, all_runs["tight"], config.budget, tmp_path)
    assert names == ["tight-convergence.png", "tight-ecdf.png"]
    for png in names:
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ride_problem_tables_are_validated_at_load(tmp_path):
    base = {"experiment": {"budget": 10, "seeds": 1}, "optimizers": [{"name": "random"}]}

    def load(problem):
        return cfg.config_from_dict({**base, "problems": [problem]})

    spec = load({"problem": "ride", "objective": "SD_rms", "road_class": "D", "speed": 15.0, "s_max": 0.05,
                 "overrides": {"m": 80.0}}).problems[0]
    prob = spec.make()
    assert spec.name == "SD_rms" and spec.constrained
    assert (prob.scenario.road_class, prob.scenario.speed, prob.scenario.s_max, prob.params.m) == ("D", 15.0, 0.05,
                                                                                                  80.0)
    assert prob.fingerprint() == qcar_gym.make_problem("ride", road_class="D", speed=15.0, s_max=0.05,
                                                      m=80.0).fingerprint()
    # the resolved config reads back to the same problem (config.json of an output folder)
    again = cfg.config_from_dict(json.loads(json.dumps(load(spec.to_dict()).to_dict())))
    assert again.problems[0] == spec
    for bad, needle in [
        ({"problem": "rides", "objective": "AW_seat"}, r"problems\[0\]\.problem must be a registered problem"),
        ({"problem": "ride", "objective": "HA"}, r"problems\[0\]: unknown objective 'HA' for problem 'ride'.*AW_seat"),
        ({"problem": "ride"}, r"problems\[0\]\.objective is required"),
        ({"problem": "ride", "objective": "AW_seat", "road": "step"}, r"problems\[0\]: unknown keyword\(s\) \['road'\]"),
        ({"problem": "ride", "objective": "AW_seat", "roadclass": "C"}, r"unknown keyword\(s\) \['roadclass'\]"),
        ({"problem": "ride", "objective": "AW_seat", "road_class": "Z"}, r"problems\[0\]: road_class must be one of"),
        ({"problem": "ride", "objective": "AW_seat", "speed": -1.0}, r"speed must be a finite number > 0"),
        ({"problem": "ride", "objective": "AW_seat", "s_max": 0}, r"s_max must be a finite number > 0"),
        ({"problem": "ride", "objective": "AW_seat", "overrides": {"mass": 1.0}}, r"unknown keyword\(s\) \['mass'\]"),
        ({"objective": "AW_seat"}, r"unknown objective 'AW_seat'"),  # a paper table: paper objectives only
        ({"objective": "HA", "road_class": "C"}, r"problems\[0\]: unknown parameter\(s\) \['road_class'\]"),
    ]:
        with pytest.raises(ValueError, match=needle):
            load(bad)


def test_objectives_override_adds_a_default_ride_problem():
    config, _ = cfg.load_config(None)
    narrowed = cfg.with_overrides(config, objectives=["AW_seat", "HA"])
    assert [p.name for p in narrowed.problems] == ["AW_seat", "HA"]
    assert narrowed.problems[0].problem == "ride" and narrowed.problems[1].problem == "paper"
    extra = cfg.with_overrides(config, objectives=["DTL"])
    assert extra.problems[0].problem == "ride" and extra.problems[0].objective == "DTL"
    with pytest.raises(ValueError, match=r"--objectives: no registered problem has an objective 'speed'"):
        cfg.with_overrides(config, objectives=["speed"])


def test_percentiles_keep_inf():
    v = np.array([[1.0, math.inf], [3.0, math.inf], [math.inf, math.inf]])
    np.testing.assert_array_equal(stats.percentiles(v, 50, axis=0), [3.0, math.inf])
    np.testing.assert_array_equal(stats.percentiles(np.array([1.0, 2.0, math.inf]), [25, 50, 75]),
                                  [1.5, 2.0, math.inf])
    finite = np.random.default_rng(0).random((7, 3))
    np.testing.assert_array_equal(stats.percentiles(finite, [25, 50, 75], axis=0),
                                  np.percentile(finite, [25, 50, 75], axis=0))


def test_ioh_export_of_a_ride_sweep_counts_only_feasible_evaluations(ride_sweep, tmp_path):
    from experiments.report import ioh as ioh_export

    out, _, rows = ride_sweep
    config = cfg.read_saved_config(out)
    summary = ioh_export.export(out, tmp_path / "ioh", scale="gap")
    assert summary.runs == len(rows) and summary.skipped == 0
    json.loads(json.dumps(json.loads((tmp_path / "ioh" / "random" / "IOHprofiler_f3_tight.json").read_text()),
                          allow_nan=False))  # strict JSON even with never-feasible runs
    back = ioh_export.read_export(tmp_path / "ioh")
    for run in runner.plan_runs(config):
        if not run.problem.constrained:
            continue
        r = next(r for r in rows if r["problem"] == run.problem.name and r["optimizer"] == run.optimizer.name
                 and int(r["seed_index"]) == run.seed_index)
        evals, y = back[(run.optimizer.name, run.problem.name)]["runs"][run.seed_index]
        tr = _trace(out, r)
        f_ref = float(r["f_ref"])
        # best feasible so far at every evaluation, recomputed from f and the violation (not from tr["best"])
        want = np.minimum.accumulate(np.where(tr["violation"] == 0, (tr["f"] - f_ref) / abs(f_ref), np.inf))
        step = np.searchsorted(evals, np.arange(1, 41), side="right") - 1
        got = np.where(step >= 0, np.minimum.accumulate(y)[np.maximum(step, 0)], np.inf)
        np.testing.assert_allclose(got, want, rtol=1e-12)
        assert evals[0] == 1 and evals[-1] == 40  # ioh's rows: the first and the last evaluation of every run
        last = (tr["f"][-1] - f_ref) / abs(f_ref) if tr["violation"][-1] == 0 else np.inf
        assert y[-1] == pytest.approx(last, rel=1e-12)  # the last row is the last evaluation's own value
        meta = back[(run.optimizer.name, run.problem.name)]["meta"]["scenarios"][0]["runs"][run.seed_index]
        if r["feasible"] == "False":
            assert list(y) == [np.inf, np.inf] and meta["best"] == {"evals": 40, "y": None, "x": None}
        else:
            assert meta["best"]["y"] == pytest.approx(float(r["gap"]), rel=1e-12)


def test_ioh_export_of_a_ride_sweep_loads_in_iohinspector(ride_sweep, tmp_path):
    """IOHprofiler's own analysis package numbers runs by their ``evaluations == 1`` row: it loads every run,
    with the same best-so-far values as the traces (feasible only), infeasible ones as no value reached."""
    iohinspector = pytest.importorskip("iohinspector")
    from experiments.report import ioh as ioh_export

    out, _, rows = ride_sweep
    ioh_export.export(out, tmp_path / "ioh", scale="gap")
    manager = iohinspector.DataManager()
    manager.add_folder(str(tmp_path / "ioh"))
    assert manager.n_runs == len(rows)
    data = manager.load(monotonic=False, include_meta_data=True)
    for r in rows:
        got = data.filter((data["algorithm_name"] == r["optimizer"]) & (data["function_name"] == r["problem"]))
        run_ids = sorted(set(got["run_id"].to_list()))
        assert len(run_ids) == 2  # both seeds of the pair
        this = got.filter(got["run_id"] == run_ids[int(r["seed_index"])]).sort("evaluations")
        tr = _trace(out, r)
        f_ref = float(r["f_ref"])
        ok = tr["violation"] == 0
        want = np.minimum.accumulate(np.where(ok, (tr["f"] - f_ref) / abs(f_ref), np.inf))
        evals = this["evaluations"].to_numpy().astype(int)
        assert evals[0] == 1 and evals[-1] == 40
        np.testing.assert_allclose(np.minimum.accumulate(this["raw_y"].to_numpy()), want[evals - 1], rtol=1e-12)
