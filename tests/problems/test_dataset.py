"""The dataset of optimal designs: builder, files, resume, CLI/config, and the datasets shipped in the package."""

from __future__ import annotations

import json

import numpy as np
import pytest

import qcar_gym
from qcar_gym.problems.datasets import Sampling, read_dataset, shipped_dataset

from experiments.tracks.dataset import build_dataset
from tests.support.tolerances import STORED_G_ATOL
from tests.support.sampling import face_or_inside

DESIGN = ("k_c", "c_c", "k_s", "c_s")


def test_build_writes_csv_parquet_and_card(small_ride_dataset):
    out = small_ride_dataset  # build_dataset("ride", ..., sampling=Sampling("uniform", n=3, seed=5)): conftest.py
    d = read_dataset(out)
    card = d.card
    assert card["problem"] == "ride" and card["objective"] == "AW_seat" and card["rows"] == 3
    assert card["sampling"] == {"method": "uniform", "n": 3, "seed": 5, "generator": "numpy.random.default_rng"}
    assert card["package_version"] == qcar_gym.__version__
    assert "1e-6" in card["solver"]["accuracy"] and card["solver"]["name"].endswith("constrained_reference_minimum")
    assert set(card["files"]) == {"dataset.csv", "dataset.parquet"}
    # the conditions are the seeded uniform sample
    want = qcar_gym.condition_space("ride").sample(np.random.default_rng(5), 3)
    for k in want:
        np.testing.assert_array_equal(d.columns[k], want[k])
    import pyarrow.parquet as pq

    table = pq.read_table(out / "dataset.parquet").to_pydict()
    assert list(table) == list(d.columns)
    for k, col in d.columns.items():
        np.testing.assert_array_equal(np.asarray(table[k], dtype=col.dtype), col)
    # each feasible row: the design is feasible at its condition and the stored values are its evaluation
    for i in range(3):
        cond = {k: d.columns[k][i].item() for k in want}
        prob = qcar_gym.make_problem("ride", **cond)
        if not d.columns["feasible"][i]:
            assert np.isnan(d.columns["objective"][i])
            continue
        x = np.array([d.columns[k][i] for k in DESIGN])
        m, g = prob.evaluate(x), prob.constraints(x)
        assert all(g[k][0] <= 0 for k in g)
        assert d.columns["objective"][i] == m["AW_seat"][0]
        for k in ("DTL", "SD_rms", "rattle"):
            assert d.columns[k][i] == {**m, **g}[k][0]


def test_interrupted_build_keeps_rows_and_resumes(tmp_path):
    # two seeded conditions: the first row is solved, then the build is interrupted; the rerun solves the second only
    # (seed 5 draws the driver masses of small_ride_dataset's first two rows, whose kept grids then serve the solves)
    sampling = Sampling("uniform", n=2, seed=5)
    solved = []

    def stop_after_one(i, row):
        solved.append(i)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_dataset("ride", tmp_path, sampling=sampling, progress=False, on_row=stop_after_one)
    assert solved == [0] and len((tmp_path / "rows.jsonl").read_text().splitlines()) == 1
    assert not (tmp_path / "card.json").exists()
    again = []
    build_dataset("ride", tmp_path, sampling=sampling, progress=False, on_row=lambda i, r: again.append(i))
    assert again == [1]  # only the unfinished row is solved
    d = read_dataset(tmp_path)
    assert len(d) == 2 and d.card["rows_solved_this_call"] == 1
    want = qcar_gym.condition_space("ride").sample(np.random.default_rng(5), 2)
    assert d.columns["road_class"].tolist() == want["road_class"].tolist()
    with pytest.raises(ValueError, match="holds another dataset"):
        build_dataset("ride", tmp_path, sampling=Sampling("uniform", n=2, seed=0), progress=False)


def test_grid_sampling_has_every_road_class():
    # one level per continuous condition: its midpoint, at each of the five road classes
    c = Sampling("grid", levels=(("m", 1), ("speed", 1))).conditions(qcar_gym.condition_space("ride"))
    assert c["road_class"].tolist() == list("ABCDE")
    lo_m, hi_m = qcar_gym.condition_space("ride").ranges["m"]
    assert np.all(c["m"] == 0.5 * (lo_m + hi_m))


def test_cli_and_config(tmp_path, capsys):
    from experiments.config.dataset import dataset_config_from_dict, load_dataset_config
    from qcar_gym.cli import main

    cfg = tmp_path / "d.toml"
    grid = dataset_config_from_dict({"dataset": {"sampling": "grid", "levels": {"m": 1, "speed": 2}}})
    assert grid.sampling_spec().levels == (("m", 1), ("speed", 2))
    assert len(grid.sampling_spec().conditions(qcar_gym.condition_space("ride"))["m"]) == 10
    # seed 5: the first driver mass of small_ride_dataset, whose kept grids serve the solve
    cfg.write_text('[dataset]\nproblem = "ride"\nn = 2\nseed = 5\n'
                   f'out = "{tmp_path / "u"}"\n[dataset.problem_kwargs]\ns_max = 0.05\n')
    c = load_dataset_config(cfg)
    assert c.n == 2 and dict(c.problem_kwargs) == {"s_max": 0.05}
    assert main(["dataset", "--config", str(cfg), "--n", "1", "--no-progress"]) == 0  # the flag overrides n
    assert "wrote 1 conditions" in capsys.readouterr().out
    card = json.loads((tmp_path / "u" / "card.json").read_text())
    assert card["problem_kwargs"] == {"s_max": 0.05} and card["sampling"] == {
        "method": "uniform", "n": 1, "seed": 5, "generator": "numpy.random.default_rng"}
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['size'\]"):
        dataset_config_from_dict({"dataset": {"size": 3}})
    with pytest.raises(ValueError, match="sampling method"):
        dataset_config_from_dict({"dataset": {"sampling": "sobol"}})
    with pytest.raises(ValueError, match="unknown problem 'nope'"):
        dataset_config_from_dict({"dataset": {"problem": "nope"}})
    assert main(["dataset", "--problem", "ride", "--n", "0", "--out", str(tmp_path / "z"), "--no-progress"]) == 64


def test_shipped_ride_dataset_is_its_documented_grid_and_optimal():
    """The shipped grid (5 masses x 6 speeds x 5 classes): every feasible row's design is feasible and no design
    of an independent seeded random sample at that condition is better; at the infeasible rows the sample finds
    no feasible design either."""
    d = shipped_dataset("ride")
    assert d is not None and len(d) == 150
    assert sorted(set(d.columns["m"])) == [50.0, 65.0, 80.0, 95.0, 110.0]
    assert sorted(set(d.columns["speed"])) == [10.0, 15.0, 20.0, 25.0, 30.0, 35.0]
    prob = qcar_gym.make_problem("ride")
    b = prob.bounds
    # each coordinate on its lower face, its upper face or uniform inside (1/3 each: optima sit on faces). Measured:
    # the best feasible sample is within 0.3-9 % of each row's optimum (3 000 uniform designs: 12-18 %, and none
    # feasible at one feasible row)
    X = face_or_inside(b, 1500, np.random.default_rng(0))
    rows = list(range(0, 150, 13))
    n = len(X)
    XX = np.tile(X, (len(rows), 1))
    cond = {k: np.repeat(d.columns[k][rows], n) for k in ("m", "speed", "road_class")}
    f = prob.objective("AW_seat")(XX, conditions=cond).reshape(len(rows), n)
    g = prob.constraint_function()(XX, conditions=cond).reshape(len(rows), n, 2)
    ok = (g <= 0).all(axis=2)
    for j, i in enumerate(rows):
        if d.columns["feasible"][i]:
            x = np.array([d.columns[k][i] for k in DESIGN])
            c = {k: d.columns[k][i].item() for k in ("m", "speed", "road_class")}
            assert (qcar_gym.make_problem("ride", **c).constraint_function()(x) <= STORED_G_ATOL).all()
            if ok[j].any():
                assert d.columns["objective"][i] <= f[j][ok[j]].min() * (1 + 1e-6)
        else:
            assert not ok[j].any()
    # the fingerprints are those of the problems at the rows' conditions (the lookup key of the env and
    # reference_for)
    c = {k: d.columns[k][7].item() for k in ("m", "speed", "road_class")}
    assert d.columns["fingerprint"][7] == qcar_gym.make_problem("ride", **c).fingerprint()


def test_reference_for_serves_shipped_rows():
    d = shipped_dataset("ride")
    i = int(np.flatnonzero(d.columns["feasible"])[0])
    c = {k: d.columns[k][i].item() for k in ("m", "speed", "road_class")}
    ref = qcar_gym.reference_for("ride", c)
    assert ref.fun == d.columns["objective"][i] and ref.x.tolist() == [d.columns[k][i] for k in DESIGN]


def test_shipped_paper_dataset_holds_each_masss_optimum_and_ideal_point():
    """At the grid masses: the stored ideal point and J_mixed optimum are no worse than an independent seeded
    random sample evaluated per row at that mass (1e-6), and per-row J_mixed uses that ideal point."""
    from qcar_gym.metrics.definitions import MIXED_TERMS, mixed_objective

    d = shipped_dataset("paper")
    assert d is not None and d.columns["m"].tolist() == [50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0]
    prob = qcar_gym.make_problem("paper")
    b = prob.bounds
    X = b[:, 0] + np.random.default_rng(1).random((1500, 4)) * (b[:, 1] - b[:, 0])
    for i in (0, 3, 6):
        mass = float(d.columns["m"][i])
        met = prob.metrics(X, conditions={"m": mass})
        ideal = {k: float(d.columns[f"ideal_{k}"][i]) for k in MIXED_TERMS}
        for k in MIXED_TERMS:
            assert ideal[k] <= met[k].min() * (1 + 1e-6)
        assert d.columns["objective"][i] <= mixed_objective(met, ideal).min() * (1 + 1e-6)
        x = np.array([d.columns[k][i] for k in DESIGN])
        j = prob.evaluate(x, conditions={"m": mass})["J_mixed"][0]  # per-row J_mixed: the dataset's ideal point
        assert j == pytest.approx(d.columns["objective"][i], rel=1e-9)
        assert d.columns["fingerprint"][i] == qcar_gym.make_problem("paper", m=mass).fingerprint()
