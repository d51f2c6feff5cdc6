"""IOHanalyzer export: files in the IOHprofiler format, read back and compared with the run traces."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.config import config_from_dict
from experiments.report import ioh as ioh_export
from tests.support import sweep as runner
from qcar_gym.cli import main as qcar_main


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("ioh") / "bench"
    config = config_from_dict({
        "experiment": {"budget": 40, "seeds": 2, "out": str(out), "master_seed": 3},
        "problems": [{"objective": "SD"}, {"objective": "CF"}],
        "optimizers": [{"name": "random"}, {"name": "ga-m", "method": "ga",
                                            "options": {"preset": "matlab", "population": 8}}],
    })
    runner.run_sweep(config, progress=False)
    return config, out


def test_round_trip_reproduces_every_best_so_far_trace(sweep, tmp_path):
    config, out = sweep
    summary = ioh_export.export(out, tmp_path / "ioh")
    assert summary.runs == 8 and summary.skipped == 0 and len(summary.meta_files) == 4
    back = ioh_export.read_export(tmp_path / "ioh")
    assert set(back) == {(o, p) for o in ("random", "ga-m") for p in ("SD", "CF")}
    import qcar_gym

    prob = qcar_gym.make_problem("paper")
    for run in runner.plan_runs(config):
        entry = back[(run.optimizer.name, run.problem.name)]
        meta = entry["meta"]
        assert meta["function_id"] == [p.name for p in config.problems].index(run.problem.name) + 1
        assert meta["maximization"] is False and meta["attributes"] == ["evaluations", "raw_y"]
        assert json.loads(meta["algorithm"]["info"])["method"] == run.optimizer.method
        evals, y = entry["runs"][run.seed_index]
        tr = runner.read_trace(runner.run_paths(run, out)[1])
        f_ref = prob.reference(run.problem.objective).fun  # independent of the exported files
        # the best-so-far at every evaluation, rebuilt from the improvement rows, equals the trace's
        step = np.searchsorted(evals, np.arange(1, 41), side="right") - 1
        np.testing.assert_array_equal(np.minimum.accumulate(y)[step], tr["best"] / f_ref)
        assert evals[0] == 1 and evals[-1] == 40 and np.all(np.diff(evals) > 0)
        r = meta["scenarios"][0]["runs"][run.seed_index]
        assert r["evals"] == 40 and r["best"]["y"] == tr["best"][-1] / f_ref
        np.testing.assert_array_equal(r["best"]["x"], tr["X"][r["best"]["evals"] - 1])


def test_meta_has_the_ioh_writer_schema_and_escapes_quotes(sweep, tmp_path):
    """Same keys as the ``ioh`` package's own Analyzer logger writes, and valid JSON with quotes in info."""
    _, out = sweep
    ioh = pytest.importorskip("ioh")
    ioh_export.export(out, tmp_path / "ioh")
    ours = json.loads(next((tmp_path / "ioh" / "random").glob("*.json")).read_text())
    prob = ioh.wrap_problem(lambda x: float(np.sum(np.square(x))), name="sq", dimension=4, lb=0.0, ub=1.0)
    logger = ioh.logger.Analyzer(root=str(tmp_path), folder_name="ref", algorithm_name="a", algorithm_info="i")
    prob.attach_logger(logger)
    for x in np.random.default_rng(0).random((5, 4)):
        prob(x)
    prob.reset()
    logger.close()
    theirs = json.loads(next((tmp_path / "ref").glob("*.json")).read_text())
    assert set(ours) == set(theirs)
    assert set(ours["scenarios"][0]) == set(theirs["scenarios"][0])
    assert set(ours["scenarios"][0]["runs"][0]) == set(theirs["scenarios"][0]["runs"][0])
    assert set(ours["scenarios"][0]["runs"][0]["best"]) == set(theirs["scenarios"][0]["runs"][0]["best"])
    # the ga-m options hold a JSON string with quotes: still strict JSON
    ga = json.loads(next((tmp_path / "ioh" / "ga-m").glob("*.json")).read_text())
    assert json.loads(ga["algorithm"]["info"])["options"] == {"preset": "matlab", "population": 8}


def test_scales_improvements_and_errors(sweep, tmp_path):
    _, out = sweep
    np.testing.assert_array_equal(ioh_export.improvement_rows(np.array([3.0, 4.0, 2.0, 2.0, 5.0])), [0, 2, 4])
    np.testing.assert_array_equal(ioh_export.improvement_rows(np.array([3.0, 1.0])), [0, 1])
    # ioh's Analyzer: the first evaluation even when it reaches nothing, and the last one even when it is worse
    np.testing.assert_array_equal(ioh_export.improvement_rows(np.array([np.inf, np.inf, 2.0, 3.0, 4.0])), [0, 2, 4])
    np.testing.assert_array_equal(ioh_export.improvement_rows(np.array([np.inf])), [0])
    np.testing.assert_allclose(ioh_export.scaled(np.array([2.0, 3.0]), 2.0, "gap"), [0.0, 0.5])
    with pytest.raises(ValueError, match="scale='log'"):
        ioh_export.export(out, tmp_path / "x", scale="log")
    with pytest.raises(ValueError, match="f_ref > 0"):
        ioh_export.scaled(np.array([1.0]), 0.0, "ratio")
    bad = tmp_path / "bad.dat"
    bad.write_text("evaluations raw_y\n1 2.0\n3\n")
    with pytest.raises(ValueError, match="does not match the header"):
        ioh_export.read_dat(bad)


def test_report_command_exports(sweep, tmp_path, capsys):
    _, out = sweep
    assert qcar_main(["report", str(out), "--ioh", str(tmp_path / "cli"), "--no-figures"]) == 0  # figures: elsewhere
    assert "8 runs in 4 meta files" in capsys.readouterr().out
    assert len(list((tmp_path / "cli").glob("*/IOHprofiler_f*.json"))) == 4
