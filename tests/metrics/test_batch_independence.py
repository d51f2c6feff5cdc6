"""A design's metrics do not depend on the other designs of its batch (issue 10)."""

import numpy as np
import pytest

import qcar_gym


# 300 designs one at a time cost ~0.5 CPU-s; the README's 2 000-design figure is the slow case
@pytest.mark.parametrize("n, sizes", [(300, (7, 100, 300)),
                                      pytest.param(2000, (7, 100, 513, 2000), marks=pytest.mark.slow)])
def test_metrics_of_a_design_alone_equal_its_metrics_inside_batches(n, sizes):
    prob = qcar_gym.make_problem("paper")
    rng = np.random.default_rng(2024)
    lo, hi = prob.bounds.T
    X = lo + rng.random((n, 4)) * (hi - lo)
    # include designs with near-repeated modes, where the modal sums are most sensitive to rounding
    alone = [prob.evaluate(X[i : i + 1]) for i in range(X.shape[0])]
    ref = {k: np.concatenate([a[k] for a in alone]) for k in alone[0]}
    for size in sizes:
        parts = [prob.evaluate(X[i : i + size]) for i in range(0, X.shape[0], size)]
        for k in ref:
            got = np.concatenate([p[k] for p in parts])
            rel = np.abs(got / ref[k] - 1.0)
            assert rel.max() <= 1e-12, (k, size, int(rel.argmax()), rel.max())
            if k in ("HA", "SD", "TD", "SMA", "VDV"):
                # the closed-form integrals are computed row by row in real arithmetic: bit-identical
                np.testing.assert_array_equal(got, ref[k], err_msg=f"{k} at batch size {size}")


def test_metrics_do_not_depend_on_the_order_of_the_batch():
    prob = qcar_gym.make_problem("paper")
    rng = np.random.default_rng(7)
    lo, hi = prob.bounds.T
    X = lo + rng.random((600, 4)) * (hi - lo)
    perm = rng.permutation(600)
    a, b = prob.evaluate(X), prob.evaluate(X[perm])
    for k in a:
        assert np.max(np.abs(b[k] / a[k][perm] - 1.0)) <= 1e-12, k
