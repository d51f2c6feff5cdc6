"""The amortised track of qcar bench: config validation, end to end on a tiny budget (regret >= 0 against the
reference optima, checked through single-condition problems), budgets charged, seeds reproducible, held-out test
set, and the report."""

import json

import numpy as np
import pytest

import qcar_gym
from experiments.tracks.amortised.held_out import HeldOutSet, held_out_rounds
from experiments.tracks.amortised.pieces import dataset_curve
from experiments.tracks.amortised.track import read_method, run_amortised, track_dir
from experiments.config import config_from_dict

# Two held-out conditions and K = 1 training condition: each one a constrained reference solve (0.5 s CPU); nested
# sizes K (the dataset curve, each K charged its solves) are checked by hand in test_dataset_designs_by_hand.
# tests/test_amortised_jobs.py draws from the same test-set stream (same name, ranges and master seed), so in one
# pytest process its in-process runs find these optima solved.
TINY = {
    "name": "tiny", "test_size": 2, "budget": 96, "methods": ["rl", "cmaes", "dataset"], "dataset_sizes": [1],
    "ranges": {"road_class": ["A", "B"], "speed": [10.0, 20.0]},
    "options": {"rl": {"n_envs": 4, "rollouts": 2, "net_arch": [8], "n_epochs": 2}},  # 2 PPO updates of 2 epochs
}


def _config(out, master_seed=3, **changes):
    return config_from_dict({"experiment": {"out": str(out), "master_seed": master_seed},
                             "amortised": [{**TINY, **changes}]})


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("amortised")
    cfg = _config(out)
    assert run_amortised(cfg, progress=False) == 0
    return cfg


def test_end_to_end_regret_nonnegative_and_budgets(tiny_run):
    cfg = tiny_run
    spec = cfg.amortised[0]
    test = json.loads((track_dir(cfg.out, spec) / "test_set.json").read_text())
    assert len(test["conditions"]) == 2
    for method in spec.methods:
        rec = read_method(cfg.out, spec, method, 0, cfg.master_seed)
        assert rec is not None and rec["error"] is None, rec and rec.get("traceback")
        for point in rec["curve"]:
            assert len(point["regret"]) == 2
            assert min(point["regret"]) >= -1e-6, (method, point)
        evals = [p["evaluations"] for p in rec["curve"]]
        assert evals == sorted(evals)
        if method != "dataset":
            assert evals[-1] <= spec.budget
        # the final designs' regret recomputed through single-condition problems (not the per-row batch)
        X = np.array(rec["designs"])
        for i, c in enumerate(test["conditions"]):
            prob = qcar_gym.make_problem("ride", **c)
            s = prob.objective("AW_seat")(X[i]) + test["penalty"] * prob.violation(X[i])
            f_star = prob.reference("AW_seat").fun
            assert test["optimum"][i] == pytest.approx(f_star, rel=1e-12)
            assert rec["curve"][-1]["regret"][i] == pytest.approx(float(s[0] - f_star), rel=1e-9, abs=1e-12)


def test_dataset_is_charged_the_solver_and_held_out(tiny_run):
    cfg = tiny_run
    spec = cfg.amortised[0]
    rec = read_method(cfg.out, spec, "dataset", 0, cfg.master_seed)
    test = json.loads((track_dir(cfg.out, spec) / "test_set.json").read_text())
    (train,) = rec["train_conditions"]
    assert train not in test["conditions"]
    solved = qcar_gym.reference_for("ride", train)
    assert [p["evaluations"] for p in rec["curve"]] == [solved.nfev]
    # K = 1: every test condition gets the single solved design (its regret recomputed at each condition)
    X = np.array(rec["designs"])
    np.testing.assert_array_equal(X, np.tile(solved.x, (2, 1)))
    for i, c in enumerate(test["conditions"]):
        prob = qcar_gym.make_problem("ride", **c)
        s = prob.objective("AW_seat")(solved.x) + test["penalty"] * prob.violation(solved.x)
        assert rec["curve"][0]["regret"][i] == pytest.approx(float(s[0]) - test["optimum"][i], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("idw", [False, True], ids=["nearest", "idw"])
def test_dataset_designs_by_hand(tmp_path, idw):
    """``dataset``: the solved design of the nearest training condition; ``dataset-idw``: the inverse-distance
    weighted mean of the 3 nearest ones' designs (normalised box coordinates); distances in condition coordinates
    scaled to the ranges. Given conditions, optima and designs: nothing is solved."""
    spec = _config(tmp_path, methods=["dataset-idw"], dataset_sizes=[2, 4], penalty=1.0, options={}).amortised[0]
    conds = [{"m": 60.0, "speed": 12.0, "road_class": "B"}, {"m": 100.0, "speed": 18.5, "road_class": "B"}]
    test = HeldOutSet(spec, conditions=conds, optima=[0.1, 0.2])
    tm, ts = np.array([55.0, 95.0, 70.0, 104.0]), np.array([11.0, 19.0, 15.0, 12.0])
    train = [{"m": m, "speed": s, "road_class": "B"} for m, s in zip(tm, ts)]
    lo, hi = test.base.bounds.T
    designs = lo + np.random.default_rng(0).random((4, 4)) * (hi - lo)
    solved = [{"x": list(x), "fun": 0.0, "nfev": 100 + j} for j, x in enumerate(designs)]
    curve, X, extra = dataset_curve(test, spec, train, solved, idw=idw)
    assert [p["evaluations"] for p in curve] == [100 + 101, 100 + 101 + 102 + 103]  # K = 2, 4: nested, charged
    assert extra == {"train_conditions": train, "solver_nfev": [100, 101, 102, 103]}
    for i, c in enumerate(conds):
        d = np.hypot((c["m"] - tm) / 60.0, (c["speed"] - ts) / 10.0)  # ranges: m 50-110 kg, speed 10-20 m/s
        if not idw:
            expect = designs[np.argmin(d)]
        else:
            near = np.argsort(d)[:3]
            w = 1.0 / d[near]
            expect = lo + (hi - lo) * (w @ ((designs[near] - lo) / (hi - lo))) / w.sum()
        np.testing.assert_allclose(X[i], expect, rtol=1e-6)
        prob = qcar_gym.make_problem("ride", **c)
        s = prob.objective("AW_seat")(X[i]) + 1.0 * prob.violation(X[i])
        assert curve[-1]["regret"][i] == pytest.approx(float(s[0]) - [0.1, 0.2][i], rel=1e-9, abs=1e-12)


def test_seeds_reproducible_and_test_set_fixed(tiny_run, tmp_path):
    cfg = tiny_run
    spec = cfg.amortised[0]
    again = _config(tmp_path)
    assert run_amortised(again, progress=False) == 0
    for method in spec.methods:
        a = read_method(cfg.out, spec, method, 0, cfg.master_seed)
        b = read_method(again.out, again.amortised[0], method, 0, again.master_seed)
        assert a["curve"] == b["curve"] and a["designs"] == b["designs"], method
    # another master seed, another test set. The candidates a test set is drawn from, before any is solved (the
    # first round of held_out_rounds: as many as the set needs; each one would cost a reference solve), are
    # seeded by master seed and track name; every candidate here has a feasible design, so they ARE the test set.
    def candidates(master_seed):
        return next(held_out_rounds(spec, master_seed))

    saved = json.loads((track_dir(cfg.out, spec) / "test_set.json").read_text())["conditions"]
    assert candidates(cfg.master_seed) == saved  # like is compared with like below
    assert candidates(cfg.master_seed + 1) != saved


def test_report_section(tiny_run):
    from experiments.report.amortised import amortised_section

    lines = amortised_section(tiny_run, tiny_run.out)
    text = "\n".join(lines)
    assert "Amortised track `tiny`" in text and "| rl |" in text and "| dataset |" in text
    assert (track_dir(tiny_run.out, tiny_run.amortised[0]).parent.parent / "amortised-tiny.png").is_file()


@pytest.mark.parametrize("change, match", [
    ({"bogus": 1}, "unknown key"),
    ({"methods": ["rl", "nope"]}, "nope"),
    ({"methods": []}, "methods"),
    ({"budget": 1}, "budget"),
    ({"dataset_sizes": [2, 1]}, "dataset_sizes"),
    ({"ranges": {"speed": [5.0, 20.0]}}, "speed"),
    ({"ranges": {"road_class": ["Z"]}}, "road_class"),
    ({"options": {"de": {"x": 1}}}, "not in methods"),
    ({"penalty": -1.0}, "penalty"),
    ({"options": {"rl": {"gamma": 0.9}}}, "gamma"),
    ({"problem": "nope"}, "nope"),
])
def test_bad_config(tmp_path, change, match):
    with pytest.raises(ValueError, match=match):
        _config(tmp_path, **change)


def test_amortised_only_config_roundtrips(tmp_path):
    cfg = _config(tmp_path)
    again = config_from_dict(cfg.to_dict())
    assert again == cfg and cfg.problems == () and cfg.amortised[0].methods == ("rl", "cmaes", "dataset")


def test_default_config_has_a_small_amortised_track_and_narrowing_drops_it():
    from experiments.config import load_config, with_overrides

    config, _ = load_config(None)
    (track,) = config.amortised
    assert track.test_size == 32 and {"rl", "cmaes", "dataset"} <= set(track.methods)
    assert with_overrides(config, optimizers=["random"]).amortised == ()
    assert with_overrides(config, seeds=2).amortised == config.amortised
