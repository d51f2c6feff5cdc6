"""The block-Toeplitz sampled-road evaluator against the 8x8 sampled response, and batch independence."""

import numpy as np
import pytest

from qcar_gym.metrics.definitions import METRICS, response_metrics
from qcar_gym.model.params import make_params
from qcar_gym.metrics.road import road_metrics
from qcar_gym.model.roads import BumpRoad, ISO8608Road
from qcar_gym.model.simulate import simulate


def _designs(p, n, seed):
    lo, hi = p.bounds_array.T
    return lo + np.random.default_rng(seed).random((n, 4)) * (hi - lo)


@pytest.mark.parametrize("road", [BumpRoad(), ISO8608Road(road_class="C", speed=20.0, seed=1)])
def test_full_horizon_matches_sampled_response(road):
    """T = 5 s (5001 samples, not a multiple of the block): every metric within 1e-9 of simulate + trapezoid."""
    p = make_params("paper")
    X = _designs(p, 5, seed=3)
    z_r = road.profile(p.t, p.h)
    fast = road_metrics(p, X, z_r)
    slow = response_metrics(simulate(p, X, z_r), p.dt)
    for k in METRICS:
        np.testing.assert_allclose(fast[k], slow[k], rtol=1e-9, err_msg=k)


def test_horizon_shorter_than_a_block_and_road_starting_off_zero():
    # 15 samples, under one block. The head acceleration grows like t^3 here, a cancellation of modal terms
    # (and of state terms in simulate): the two exact methods agree to ~1e-9 only, hence 1e-8 on this case.
    p = make_params("paper", T=0.014)
    X = _designs(p, 3, seed=4)
    z_r = 0.01 + 0.02 * np.sin(np.arange(p.t.size))  # z_r(0) != 0: a step at t = 0 as well
    fast = road_metrics(p, X, z_r)
    slow = response_metrics(simulate(p, X, z_r), p.dt)
    for k in METRICS:
        np.testing.assert_allclose(fast[k], slow[k], rtol=1e-8, err_msg=k)


def test_design_metrics_do_not_depend_on_batch_neighbours():
    p = make_params("paper", T=1.0)
    z_r = ISO8608Road(road_class="D", speed=15.0, seed=2).profile(p.t, p.h)
    X = _designs(p, 600, seed=5)  # crosses the design chunks
    together = road_metrics(p, X, z_r)
    picks = [0, 31, 32, 511, 512, 599]
    for i in picks:
        alone = road_metrics(p, X[i : i + 1], z_r)
        shuffled = road_metrics(p, np.vstack([X[i], X[::-7][:40]]), z_r)
        for k in METRICS:
            assert alone[k][0] == pytest.approx(together[k][i], rel=1e-12, abs=0), (k, i)
            assert shuffled[k][0] == pytest.approx(together[k][i], rel=1e-12, abs=0), (k, i)


def test_wrong_road_length_raises():
    p = make_params("paper", T=1.0)
    with pytest.raises(ValueError, match="z_r"):
        road_metrics(p, _designs(p, 2, 0), np.zeros(10))
