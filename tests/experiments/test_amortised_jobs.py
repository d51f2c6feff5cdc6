"""The amortised track on the sweep's worker pool: the same files and report for --jobs 1 and 2, a resumed track
reuses its test set and finished methods, and an interrupted one keeps the methods it finished."""

from __future__ import annotations

import json
import pickle

import pytest

from experiments.config import config_from_dict
from experiments.report.amortised import amortised_section
from experiments.tracks.amortised import held_out, pieces, track
from experiments.tracks.amortised.track import method_path, read_method, run_amortised, track_dir

# The test set of tests/test_amortised.py (same name, ranges, size and master seed: the same two conditions, so in
# one pytest process the in-process runs here find their optima solved; spawned workers solve them again). A fixed
# penalty: the default one (the exact-penalty rule over the test set, 0.3 s CPU each time a test set is assembled)
# is test_amortised.py's; here only the equality of the files matters. (A dataset baseline's training solves
# through the pool: the slow RL variant below, with dataset-idw; the dataset designs: test_amortised.py.)
TINY = {
    "name": "tiny", "test_size": 2, "budget": 32, "methods": ["random", "de"], "dataset_sizes": [1],
    "ranges": {"road_class": ["A", "B"], "speed": [10.0, 20.0]}, "penalty": 100.0,
}
# (random search: CMA-ES is the same through the pool, but importing cma costs each spawned worker 1.2 s CPU)
RL = {"methods": ["rl", "cmaes", "dataset-idw"], "options": {"rl": {"n_envs": 4, "rollouts": 2, "net_arch": [8]}}}


def _config(out, **changes):
    return config_from_dict({"experiment": {"out": str(out), "master_seed": 3}, "amortised": [{**TINY, **changes}]})


def _same_for_jobs_1_and_2(tmp_path_factory, **changes):
    one = _config(tmp_path_factory.mktemp("jobs1"), **changes)
    two = _config(tmp_path_factory.mktemp("jobs2"), **changes)
    assert run_amortised(one, progress=False, jobs=1) == 0
    assert run_amortised(two, progress=False, jobs=2) == 0
    assert _files(one) == _files(two)  # curves (regrets, feasibility, evaluations), designs, training conditions
    # the report's numbers: the same table (tables only: the section's figure is drawn in test_amortised.py)
    assert amortised_section(one, one.out, figures=False) == amortised_section(two, two.out, figures=False)
    return one, two


def _files(cfg) -> dict:
    spec = cfg.amortised[0]
    recs = {m: read_method(cfg.out, spec, m, 0, cfg.master_seed) for m in spec.methods}
    for rec in recs.values():
        assert rec is not None and rec["error"] is None, rec and rec.get("traceback")
        rec.pop("cpu_s")  # where the CPU time was spent is the one thing jobs may change
    test = json.loads((track_dir(cfg.out, spec) / "test_set.json").read_text())
    return {"records": recs, "test_set": test}


def test_pieces_and_their_results_cross_a_process_boundary_unchanged(tmp_path, monkeypatch):
    """What the pool adds to --jobs 1: each piece goes to a worker pickled, runs there by name, and its result
    comes back pickled. With that boundary in this process, the track's files equal a plain --jobs 1 run's. (The
    spawned pool: test_jobs_1_and_2_give_the_same_results, slow; the pool code it shares with the sweep -- a dead
    worker, SIGTERM -- tests/experiments/test_bench.py and test_faults.py.)"""
    real = pieces.execute_piece
    assert pickle.loads(pickle.dumps(real)) is real
    kinds = []

    def across(piece, out_dir=None):
        kinds.append(piece.kind)
        return pickle.loads(pickle.dumps(real(pickle.loads(pickle.dumps(piece)), out_dir)))

    plain = _config(tmp_path / "plain", test_size=1, methods=["random"])
    assert run_amortised(plain, progress=False, jobs=1) == 0
    monkeypatch.setattr(track, "execute_piece", across)
    crossed = _config(tmp_path / "crossed", test_size=1, methods=["random"])
    assert run_amortised(crossed, progress=False, jobs=1) == 0
    assert {"solve", "optimise"} <= set(kinds)
    assert _files(crossed) == _files(plain)


@pytest.mark.slow  # ~1.2 CPU-s, nearly all the spawned worker's start (default cover: the test above)
def test_jobs_1_and_2_give_the_same_results(tmp_path_factory):
    """One held-out condition and one method: at --jobs 2 the pool's pieces (the test set's reference solve, then
    the optimiser run at that condition) come one at a time, so one spawned worker runs them all (each worker costs
    about 1 s CPU to start and 0.5 s to import the solver's scipy.optimize); pieces spread over two workers:
    test_jobs_1_and_2_give_the_same_results_on_two_workers and the RL variant (slow)."""
    one, _ = _same_for_jobs_1_and_2(tmp_path_factory, test_size=1, methods=["random"])
    assert len(_files(one)["records"]["random"]["curve"]) == len(held_out.CURVE_FRACTIONS)


@pytest.mark.slow
def test_jobs_1_and_2_give_the_same_results_on_two_workers(tmp_path_factory):
    """Two conditions and two methods: the pieces of each method spread over both workers. (Its one-worker
    variant, test_jobs_1_and_2_give_the_same_results, runs the same pool code.)"""
    one, _ = _same_for_jobs_1_and_2(tmp_path_factory)
    assert len(_files(one)["records"]["de"]["curve"]) == len(held_out.CURVE_FRACTIONS)


@pytest.mark.slow
def test_jobs_1_and_2_give_the_same_results_with_rl(tmp_path_factory):
    """The PPO run in a spawned worker (torch imported there) gives the in-process run's curve and designs."""
    pytest.importorskip("stable_baselines3")
    _same_for_jobs_1_and_2(tmp_path_factory, **RL)


def test_a_rerun_reuses_the_test_set_and_the_finished_methods(tmp_path, monkeypatch):
    one = _config(tmp_path)
    assert run_amortised(one, progress=False, jobs=1) == 0
    spec = one.amortised[0]
    before = _files(one)
    kept = method_path(one.out, spec, "de", 0).read_text()
    method_path(one.out, spec, "random", 0).unlink()

    def no_solving(*args, **kwargs):
        raise AssertionError("the saved test set should have been reused")

    monkeypatch.setattr(held_out, "solve_condition", no_solving)
    monkeypatch.setattr(pieces, "solve_condition", no_solving)
    assert run_amortised(one, progress=False, jobs=1) == 0
    assert method_path(one.out, spec, "de", 0).read_text() == kept  # not run again
    assert _files(one) == before


def test_an_interrupted_track_keeps_the_methods_it_finished(tmp_path, monkeypatch):
    cfg = _config(tmp_path, methods=["de", "random"])
    spec = cfg.amortised[0]
    real = pieces._optimise_one

    def interrupt_random(test, method, *args):
        if method == "random":
            raise KeyboardInterrupt
        return real(test, method, *args)

    monkeypatch.setattr(pieces, "_optimise_one", interrupt_random)
    with pytest.raises(KeyboardInterrupt):
        run_amortised(cfg, progress=False, jobs=1)
    done = read_method(cfg.out, spec, "de", 0, cfg.master_seed)
    assert done is not None and done["error"] is None
    assert not method_path(cfg.out, spec, "random", 0).exists()


def test_jobs_must_be_a_positive_integer(tmp_path):
    with pytest.raises(ValueError, match="jobs must be a positive integer"):
        run_amortised(_config(tmp_path), jobs=0)
