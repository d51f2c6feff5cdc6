"""The robust problem through the benchmark: a ``[[problems]] problem = "robust"`` table end to end (the gap of the
best FEASIBLE robust value against ``prob.reference(objective)``, summary rows recomputed from the traces, the
report's robust table), and bad robust keys refused at load (exit 64)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import qcar_gym
from experiments import config as cfg
from tests.support import sweep as runner
from qcar_gym.cli import main as qcar_main
from qcar_gym.problems.robust.problem import MassDistribution

# 4 masses per design (2 quadrature nodes for the mean, the 2-mass worst-case grid of the constraints): the problem
# of tests/test_robust_env.py (its CHEAP distribution, road C, AW_seat mean), so the reference solve, the main cost
# (about 2 s CPU), is made once per test session; the statistics' accuracy with more nodes is tests/test_robust.py's.
ROBUST = """
[experiment]
name = "tiny robust"
budget = 30
seeds = 1
master_seed = 9
out = "{out}"

[[problems]]
problem = "robust"
objective = "AW_seat"
statistic = "mean"
road_class = "C"
distribution = {{ nodes = 2, worst_points = 2 }}

[[optimizers]]
name = "random"

[[optimizers]]
name = "cmaes"
"""


@pytest.fixture(scope="module")
def robust_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    out = tmp / "out"
    path = tmp / "cfg.toml"
    path.write_text(ROBUST.format(out=out.as_posix()))
    status = qcar_main(["bench", "--config", str(path), "--no-progress", "--jobs", "1", "--no-figures"])  # tables
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return out, status, rows


def test_robust_runs_end_to_end_with_the_gap_of_the_best_feasible_value(robust_sweep):
    out, status, rows = robust_sweep
    assert status == 0 and len(rows) == 2
    prob = qcar_gym.make_problem("robust", objective="AW_seat", statistic="mean", road_class="C",
                                 distribution=MassDistribution(nodes=2, worst_points=2))
    f_ref = prob.reference("AW_seat_mean").fun
    for r in rows:
        assert r["error"] == "" and int(r["nfev"]) == 30
        assert r["problem"] == r["objective"] == "AW_seat_mean" and r["kind"] == "robust"
        tr = runner.read_trace(out / "runs" / r["problem"] / r["optimizer"] / "seed-000.npz")
        # every evaluation recomputed from the saved designs by a problem built here
        np.testing.assert_allclose(tr["f"], prob.evaluate(tr["X"])["AW_seat_mean"], rtol=1e-12)
        np.testing.assert_allclose(tr["violation"], prob.violation(tr["X"]), rtol=1e-12, atol=0)
        ok = tr["violation"] == 0
        assert not ok.all()  # infeasible evaluations occur: the constraints matter in this sweep
        assert float(r["f_ref"]) == f_ref
        x = runner.design(r)
        if ok.any():
            best = tr["f"][ok].min()
            assert r["feasible"] == "True" and float(r["best_f"]) == best >= f_ref
            assert float(r["gap"]) == pytest.approx((best - f_ref) / abs(f_ref), rel=1e-12)
            assert prob.violation(x)[0] == 0.0 and float(r["violation"]) == 0.0
        else:  # no feasible design found: no gap, the least-violating design
            assert r["feasible"] == "False" and r["gap"] == ""
            assert float(r["violation"]) == pytest.approx(tr["violation"].min(), rel=1e-12)
    assert any(r["feasible"] == "True" for r in rows)
    text = (out / "report.md").read_text()
    assert "## Robust problems" in text and "over driver masses uniform on [50, 110] kg" in text
    assert f"| AW_seat_mean | reference | {prob.reference('AW_seat_mean').x[0]:.6g} |" in text
    assert "## Ride problems" not in text
    # the reference was solved once by the sweep and shared with the runs (references.json)
    refs = json.loads((out / runner.REFERENCES_FILE).read_text())
    assert refs[prob.fingerprint()]["AW_seat_mean"]["fun"] == f_ref


def test_robust_tables_are_validated_at_load(tmp_path):
    base = {"experiment": {"budget": 10, "seeds": 1}, "optimizers": [{"name": "random"}]}

    def load(problem):
        return cfg.config_from_dict({**base, "problems": [problem]})

    spec = load({"problem": "robust", "objective": "SD_rms", "statistic": "worst", "speed": 15.0,
                 "distribution": {"kind": "normal", "mean": 75.0, "sd": 5.0}, "overrides": {"m_s": 250.0}}).problems[0]
    prob = spec.make()
    assert spec.objective == spec.name == "SD_rms_worst" and spec.constrained
    assert prob.fingerprint() == qcar_gym.make_problem(
        "robust", statistic="worst", speed=15.0, m_s=250.0,
        distribution=MassDistribution(kind="normal", mean=75.0, sd=5.0)).fingerprint()
    again = cfg.config_from_dict(json.loads(json.dumps(load(spec.to_dict()).to_dict())))
    assert again.problems[0] == spec
    paper = load({"problem": "robust", "base": "paper", "objective": "HA", "road": "bump"}).problems[0]
    assert not paper.constrained and paper.make().base.road.__class__.__name__ == "BumpRoad"
    for bad, needle in [
        ({"problem": "robust", "objective": "AW_seat", "statistic": "median"}, r"problems\[0\]: statistic must be"),
        ({"problem": "robust", "objective": "AW_seat", "base": "robust"}, r"problems\[0\]: the base of a robust problem"),
        ({"problem": "robust", "objective": "AW_seat", "distribution": "triangular"}, "distribution kind must be"),
        ({"problem": "robust", "objective": "AW_seat", "distribution": {"low": 50}},
         r"problems\[0\]: unknown distribution key\(s\) \['low'\]"),
        ({"problem": "robust", "objective": "AW_seat", "distribution": {"lo": "50"}},
         r"problems\[0\]: mass distribution lo must be a finite number"),
        ({"problem": "robust", "objective": "AW_seat", "distribution": {"lo": 40.0}}, r"lo, hi\] = \[40.0"),
        ({"problem": "robust", "objective": "AW_seat", "distribution": 3}, r"problems\[0\]: distribution must be"),
        ({"problem": "robust", "objective": "AW_seat", "overrides": {"m": 80.0}}, "m is not a keyword"),
        ({"problem": "robust", "objective": "AW_seat", "road": "bump"}, r"unknown keyword\(s\) \['road'\]"),
        ({"problem": "robust", "objective": "CF"}, r"problems\[0\]: unknown objective 'CF' for problem 'robust'"),
        ({"problem": "robust", "objective": "AW_seat", "speed": "fast"}, r"problems\[0\]: speed must be a finite"),
    ]:
        with pytest.raises(ValueError, match=needle):
            load(bad)


def test_bad_robust_config_exits_64_naming_the_field(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(ROBUST.format(out=(tmp_path / "o").as_posix()).replace('statistic = "mean"',
                                                                         'statistic = "median"'))
    assert qcar_main(["bench", "--config", str(path), "--no-progress"]) == 64
    assert "statistic must be one of ['mean', 'worst'], got 'median'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
