"""The metric kernels after the speed work: the values of the code before it (``tests/data/speed_baseline.npz``,
written at commit 4abb681 by ``tests/data/make_speed_baseline.py``), a design's numbers independent of its batch
(small batches against large ones, across the kernels' chunks), and cold reference solves unchanged."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

import qcar_gym
import qcar_gym.metrics.stationary as st
import qcar_gym.model.modes as modes_module
from qcar_gym.metrics.definitions import METRICS
from qcar_gym.metrics.road import road_metrics
from qcar_gym.metrics.step import step_metrics
from qcar_gym.model.params import make_params
from qcar_gym.model.roads import BumpRoad, ISO8608Road
from qcar_gym.model.state_space import state_space
from tests.support.tolerances import STORED_RTOL

DATA = pathlib.Path(__file__).parents[1] / "data" / "speed_baseline.npz"
VARIANCES = ("AW_seat", "AW_head", "HA", "SMA", "SD", "TD")


@pytest.fixture(scope="module")
def base():
    with np.load(DATA) as f:
        return {k: f[k] for k in f.files}


@pytest.fixture(scope="module")
def rtol(base):
    """1e-12 where LAPACK and libm round like the machine that wrote the baseline (the corners' eigenvalues
    bit-identical); :data:`tolerances.STORED_RTOL` on another CPU or build, whose eigenvalues differ."""
    p = make_params()
    A, _ = state_space(p, base["corners"])
    return 1e-12 if np.array_equal(np.linalg.eigvals(A), base["probe_lam"]) else STORED_RTOL


def _check(base, prefix: str, got: dict, rtol: float, keys=None) -> None:
    keys = [k.split("/", 1)[1] for k in base if k.startswith(prefix + "/")] if keys is None else keys
    assert keys, prefix
    for k in keys:
        want = base[f"{prefix}/{k}"]
        rel = np.abs(np.asarray(got[k]) / want - 1.0)
        assert rel.max() <= rtol, (prefix, k, int(rel.argmax()), float(rel.max()))


def _roads(p):
    return {"bump": BumpRoad().profile(p.t, p.h),
            "iso": ISO8608Road(road_class="C", speed=20.0, seed=1).profile(p.t, p.h)}


def test_step_metrics_reproduce_the_baseline(base, rtol):
    p = make_params()
    X, m = base["X"], base["m_rows"]
    _check(base, "step", step_metrics(p, np.vstack([X, base["corners"]])), rtol)
    _check(base, "step_m", step_metrics(p, X, None, m), rtol)
    _check(base, "step_h", step_metrics(p, X[:50], 0.05), rtol)
    _check(base, "step_T1", step_metrics(p.replace(T=1.0), X[:50]), rtol)
    no_vdv = step_metrics(p, X, vdv=False)
    assert set(no_vdv) == set(METRICS) - {"VDV"}
    for k, v in no_vdv.items():
        rel = np.abs(v / base[f"step/{k}"][: len(X)] - 1.0)
        assert rel.max() <= rtol, k


@pytest.mark.parametrize("road", ["bump", "iso"])
def test_road_metrics_reproduce_the_baseline(base, rtol, road):
    p = make_params()
    z_r = _roads(p)[road]
    X, m = base["X"], base["m_rows"]
    _check(base, road, road_metrics(p, X[:200], z_r), rtol)
    _check(base, f"{road}_m", road_metrics(p, X[:50], z_r, m[:50]), rtol)


def test_stationary_kernels_reproduce_the_baseline(base, rtol):
    p = make_params()
    X, m = base["X"], base["m_rows"]
    _check(base, "ride", st.unit_variances(p, np.vstack([X, base["corners"]])), rtol)
    _check(base, "ride_m", st.unit_variances(p, X, m), rtol)
    _check(base, "ride_q", st.stationary_metrics(p, X[:100], base["q_rows"], m[:100]), rtol)
    unit = st.unit_variances(p, X[:100], m[:100])
    _check(base, "ride_q", st.scaled_metrics(p, unit, base["q_rows"], m[:100]), rtol)


def test_fallback_paths_reproduce_the_baseline(base, rtol, monkeypatch):
    p = make_params()
    X = base["X"][:6]
    monkeypatch.setattr(modes_module, "COND_LIMIT", 0.0)
    monkeypatch.setattr(st, "COND_LIMIT", 0.0)
    _check(base, "step_fallback", step_metrics(p, X), rtol)
    _check(base, "bump_fallback", road_metrics(p, X, _roads(p)["bump"]), rtol)
    _check(base, "ride_fallback", st.unit_variances(p, X), rtol)


# Batch independence: every size below crosses a boundary of some kernel's chunks or groups (one design, a few,
# the solver's typical batches, several chunks) ----------------------------------------------------------------
SIZES = (1, 2, 3, 5, 8, 13, 64, 129, 300)


def _alone_and_in_batches(fn, n, sizes=SIZES):
    """``fn(rows)`` evaluates the designs ``rows`` (an index array); yields each batch size, the values of every
    design alone and those of the designs in consecutive batches of that size."""
    alone = [fn(np.array([i])) for i in range(n)]
    ref = {k: np.concatenate([a[k] for a in alone]) for k in alone[0]}
    for size in sizes:
        parts = [fn(np.arange(i, min(i + size, n))) for i in range(0, n, size)]
        yield size, ref, {k: np.concatenate([q[k] for q in parts]) for k in ref}


def _designs(n, seed, p=None):
    p = make_params() if p is None else p
    lo, hi = p.bounds_array.T
    return lo + np.random.default_rng(seed).random((n, 4)) * (hi - lo)


def test_step_metrics_are_bit_identical_alone_and_in_any_batch():
    p = make_params()
    X = _designs(300, 31)
    m = 50.0 + 60.0 * np.random.default_rng(32).random(300)
    for rows_m in (None, m):
        def fn(rows, rows_m=rows_m):
            return step_metrics(p, X[rows], None, None if rows_m is None else rows_m[rows])

        for size, ref, got in _alone_and_in_batches(fn, len(X)):
            for k in METRICS:
                np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{k} at batch {size}")


@pytest.mark.parametrize("road", ["bump", "iso"])
def test_road_metrics_alone_and_in_any_batch_agree_to_rounding(road):
    """Each design's road metrics go through BLAS products whose kernels depend on how many modes its chunk pads
    to (the largest number of upper modes in the chunk), so they may differ in the last bits (not beyond)."""
    p = make_params(T=1.0)
    z_r = _roads(p)[road]
    X = _designs(150, 41)
    for size, ref, got in _alone_and_in_batches(lambda rows: road_metrics(p, X[rows], z_r), len(X), (3, 13, 129, 150)):
        for k in METRICS:
            np.testing.assert_allclose(got[k], ref[k], rtol=1e-14, atol=0, err_msg=f"{k} at batch {size}")


def test_stationary_variances_are_bit_identical_alone_and_in_any_batch():
    p = make_params()
    X = _designs(300, 51)
    for size, ref, got in _alone_and_in_batches(lambda rows: st.unit_variances(p, X[rows]), len(X)):
        for k in VARIANCES:
            np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{k} at batch {size}")


def test_large_batches_equal_small_ones():
    """Batches larger than every kernel's chunk give each design's numbers of the design alone."""
    p = make_params()
    X = _designs(9000, 61)
    picks = np.array([0, 1, 127, 128, 255, 256, 511, 512, 4095, 4096, 8191, 8192, 8999])
    big_step, big_var = step_metrics(p, X), st.unit_variances(p, X)
    small_step, small_var = step_metrics(p, X[picks]), st.unit_variances(p, X[picks])
    for k in METRICS:
        np.testing.assert_array_equal(big_step[k][picks], small_step[k], err_msg=k)
    for k in VARIANCES:
        np.testing.assert_array_equal(big_var[k][picks], small_var[k], err_msg=k)


def test_lean_path_matches_the_lyapunov_solver_and_the_sampled_response():
    """One design at a time (the lean path) against the independent slow methods: the per-design Lyapunov solve
    of the 24-state system and the exact sampled response with the trapezoid metrics."""
    from qcar_gym.metrics.definitions import response_metrics
    from qcar_gym.model.simulate import simulate

    p = make_params()
    X = _designs(4, 71)
    q = st.road_velocity_density("C", 25.0)
    slow = st.lyapunov_metrics(p, X, q)
    step = np.full(p.t.size, p.h)
    sampled = response_metrics(simulate(p, X, step), p.dt)
    for i in range(len(X)):
        fast = st.stationary_metrics(p, X[i], q)
        for k in st.STATIONARY_METRICS:
            assert abs(fast[k][0] / slow[k][i] - 1.0) < 1e-8, (k, i)
        fast = step_metrics(p, X[i : i + 1])
        for k in METRICS:
            # the closed-form integrals are exact, the trapezoid rule is not (CF is over the same samples)
            assert abs(fast[k][0] / sampled[k][i] - 1.0) < (1e-9 if k == "CF" else 1e-6), (k, i)


# Reference solves: the same designs and values as before the speed work ---------------------------------------
# Each runs in a fresh interpreter with one BLAS thread, as the baseline was written: SLSQP's BLAS calls round
# differently with another thread count, which moves the ride optimum along its flat valley (by 2e-7 relative at
# the commit of the baseline, whatever the kernels).
_SOLVE = """\
import json, sys
import qcar_gym
case, kw, keys = json.loads(sys.argv[1])
prob = qcar_gym.make_problem(case, **kw)
solve = prob.solve_reference if case == "ride" else prob.reference
print(json.dumps({k: [list(map(float, r.x)), float(r.fun)] for k in keys for r in [solve(k)]}))
"""


def _solve_in_child(case: str, kw: dict, keys) -> dict:
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(pathlib.Path(__file__).resolve().parents[2]),
                                          os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", _SOLVE, json.dumps([case, kw, list(keys)])], capture_output=True,
                         text=True, timeout=600, check=False, env=env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _check_reference(base, label: str, case: str, kw: dict, keys, rtol) -> None:
    for k, (x, fun) in _solve_in_child(case, kw, keys).items():
        want = float(base[f"ref/{label}/{k}/fun"])
        assert abs(fun / want - 1.0) <= max(rtol, 1e-10), (label, k, fun, want)
        # the minimiser of a flat valley (J_mixed along c_c: 2e-11 in J per 1.7e-6 in c_c) is fixed only to about
        # sqrt(rounding); the minimum value above is the strict check
        np.testing.assert_allclose(x, base[f"ref/{label}/{k}/x"], rtol=1e-5, atol=0, err_msg=f"{label} {k}")


SIX = ("mixed", "HA", "CF", "SD", "TD", "SMA")


def test_step_reference_solve_is_unchanged(base, rtol):
    _check_reference(base, "paper_m80", "paper", {"m": 80.0}, SIX, rtol)


def test_ride_reference_solve_is_unchanged(base, rtol):
    _check_reference(base, "ride", "ride", {"m": 72.5, "road_class": "C", "speed": 22.5}, ("AW_seat",), rtol)


@pytest.mark.slow  # two cold road solves (11^4 grids), a few CPU-s each
@pytest.mark.parametrize("label, kw", [("bump", {"road": "bump"}),
                                       ("iso", {"road": "iso8608",
                                                "road_kwargs": {"road_class": "C", "speed": 20.0, "seed": 1}})])
def test_road_reference_solves_are_unchanged_slow(base, rtol, label, kw):
    _check_reference(base, label, "paper", kw, SIX, rtol)


def test_results_are_not_views_of_the_kept_buffers():
    """The evaluators keep their scratch arrays per thread from call to call: what one call returned must not
    change when the next call reuses those buffers."""
    p = make_params(T=1.0)
    z_r = _roads(p)["bump"]
    X1, X2 = _designs(300, 81), _designs(300, 82)
    for fn in (lambda X: step_metrics(p, X), lambda X: road_metrics(p, X, z_r), lambda X: st.unit_variances(p, X)):
        first = fn(X1)
        kept = {k: v.copy() for k, v in first.items()}
        fn(X2)
        for k in kept:
            np.testing.assert_array_equal(first[k], kept[k], err_msg=k)
