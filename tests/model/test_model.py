"""Model, simulation and metrics against independent expectations (solve_ivp, lsim, analytic limits)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import qcar_gym
from qcar_gym.metrics.definitions import METRICS, crest_factor, force_frequency_response, response_metrics, trapezoid
from qcar_gym.model.state_space import as_designs, state_space
from qcar_gym.model.params import Params, make_params
from qcar_gym.model.roads import BumpRoad, ISO8608Road, StepRoad, make_road
from qcar_gym.model.simulate import simulate
from qcar_gym.metrics.step import step_metrics


def random_designs(params: Params, n: int, seed: int) -> np.ndarray:
    lo, hi = params.bounds_array.T
    return lo + np.random.default_rng(seed).random((n, 4)) * (hi - lo)


def ivp_series(params: Params, x: np.ndarray, road) -> dict[str, np.ndarray]:
    """Independent integration of paper eqs. 1-4 (written out, not via state_space) at tight tolerance."""
    p = params
    k_c, c_c, k_s, c_s = x
    t_s = p.t
    z_r_samples = road.profile(t_s, p.h)

    def z_r(t):  # the road between samples: straight lines (first-order hold)
        return np.interp(t, t_s, z_r_samples)

    def rhs(t, y):
        zt, zp, zs, zu, vt, vp, vs, vu = y
        ft = -p.c_t * (vt - vp) - p.k_t * (zt - zp)
        fp = p.c_t * (vt - vp) + p.k_t * (zt - zp) - c_c * (vp - vs) - k_c * (zp - zs)
        fs = c_c * (vp - vs) + k_c * (zp - zs) - c_s * (vs - vu) - k_s * (zs - zu)
        fu = c_s * (vs - vu) + k_s * (zs - zu) - p.k_y * (zu - z_r(t))
        return [vt, vp, vs, vu, ft / p.m_t, fp / p.m_p, fs / p.m_s, fu / p.m_u]

    scale = max(np.abs(z_r_samples).max(), 1e-3)
    # A sampled road has a kink at every sample: max_step = dt keeps every step inside one or two sample intervals.
    # A step (z_r[0] = h, then constant) has none after t = 0, and the solver picks its own steps.
    kinks = np.any(z_r_samples[1:] != z_r_samples[1])
    sol = solve_ivp(rhs, (0, p.T), np.zeros(8), method="DOP853", t_eval=t_s, rtol=1e-12, atol=1e-15 * scale,
                    max_step=p.dt if kinks else np.inf)
    y = sol.y
    acc = np.array([rhs(t, y[:, k])[4:] for k, t in enumerate(t_s)]).T
    return {"z": y[:4], "a": acc, "z_r": z_r_samples}


@pytest.fixture(scope="module")
def paper():
    return make_params()


# The full check (3 designs over the paper's 5 s, about 1 CPU-s of solve_ivp) runs with -m slow; the default suite
# checks one design over 2 s (the integrals' exactness does not depend on the horizon).
@pytest.mark.parametrize("n_designs, T", [(1, 2.0), pytest.param(3, 5.0, marks=pytest.mark.slow)])
def test_step_metrics_match_solve_ivp(paper, n_designs, T):
    p = paper.replace(T=T)
    X = random_designs(p, n_designs, seed=1)
    fast = step_metrics(p, X)
    for i, x in enumerate(X):
        s = ivp_series(p, x, StepRoad())
        a_t, a_s = s["a"][0], s["a"][2]
        sd, td = s["z"][2] - s["z"][3], s["z"][3] - s["z_r"]
        ref = {
            "HA": 0.5 * trapezoid(a_t**2, p.dt), "CF": crest_factor(a_t),
            "SD": 0.5 * trapezoid(sd**2, p.dt), "TD": 0.5 * trapezoid(td**2, p.dt),
            "SMA": 0.5 * trapezoid(a_s**2, p.dt), "VDV": trapezoid(a_t**4, p.dt) ** 0.25,
        }
        for k in METRICS:
            assert fast[k][i] == pytest.approx(ref[k], rel=1e-6), k


# solve_ivp through an ISO road (every sample a kink of the first-order hold) is slow: 0.2 s of road costs ~1.5 CPU-s,
# 1 s ~8. Both run with -m slow; by default the sampled response on roads is checked against the modal recursion
# (test_modal_road_metrics_match_sampled_response, two exact methods) and the step response against solve_ivp.
@pytest.mark.slow
@pytest.mark.parametrize("T", [0.2, 1.0])
def test_sampled_response_matches_solve_ivp_on_random_road(T):
    p = make_params(T=T)
    road = ISO8608Road(road_class="D", speed=15.0, seed=3)
    x = random_designs(p, 1, seed=2)[0]
    resp = simulate(p, x[None], road.profile(p.t, p.h))
    s = ivp_series(p, x, road)
    zscale = np.abs(s["z"]).max()
    ascale = np.abs(s["a"]).max()
    assert np.abs(resp.z[0] - s["z"]).max() <= 1e-7 * zscale
    assert np.abs(resp.a[0] - s["a"]).max() <= 1e-6 * ascale


def test_closed_form_matches_sampled_response(paper):
    """Two methods of this package: modal closed forms vs exact discretisation + trapezoid."""
    X = random_designs(paper, 40, seed=3)
    X[:2] = [paper.classic["lower"], paper.classic["upper"]]
    fast = step_metrics(paper, X)
    slow = response_metrics(simulate(paper, X, StepRoad().profile(paper.t, paper.h)), paper.dt)
    for k in METRICS:
        np.testing.assert_allclose(fast[k], slow[k], rtol=1e-6, err_msg=k)


@pytest.mark.parametrize("road", [BumpRoad(height=0.04, length=1.0, speed=8.0),
                                  ISO8608Road(road_class="E", speed=25.0, seed=11), StepRoad()])
def test_modal_road_metrics_match_sampled_response(paper, road):
    """The modal recursion (non-step roads) against the 8x8 discretisation: two exact methods."""
    from qcar_gym.metrics.road import road_metrics

    p = paper.replace(T=2.0)
    X = random_designs(p, 11, seed=12)  # crosses a chunk boundary
    z_r = road.profile(p.t, p.h)
    fast = road_metrics(p, X, z_r)
    slow = response_metrics(simulate(p, X, z_r), p.dt)
    for k in METRICS:
        np.testing.assert_allclose(fast[k], slow[k], rtol=1e-8, err_msg=k)


def test_static_equilibrium_all_masses_settle_at_h(paper):
    X = random_designs(paper, 5, seed=4)
    A, B = state_space(paper, X)
    x_ss = np.r_[np.ones(4), np.zeros(4)] * paper.h
    np.testing.assert_allclose(np.einsum("nij,j->ni", A, x_ss) + B * paper.h, 0.0, atol=1e-9)
    p = make_params(T=40.0, dt=0.01)
    resp = simulate(p, X, StepRoad().profile(p.t, p.h))
    np.testing.assert_allclose(resp.z[:, :, -1], p.h, rtol=1e-6)
    np.testing.assert_allclose(resp.a[:, :, -1], 0.0, atol=1e-7)


def test_batch_equals_per_design(paper):
    X = random_designs(paper, 700, seed=5)  # more than one internal chunk
    batch = step_metrics(paper, X)
    for i in (0, 13, 511, 512, 699):
        single = step_metrics(paper, X[i])
        for k in METRICS:
            assert single[k][0] == pytest.approx(batch[k][i], rel=1e-12, abs=0), k


def test_scaling_with_step_height(paper):
    X = random_designs(paper, 20, seed=6)
    m1 = step_metrics(paper, X)
    m2 = step_metrics(paper.replace(h=0.2), X)
    np.testing.assert_allclose(m2["CF"], m1["CF"], rtol=1e-10)
    for k in ("HA", "SD", "TD", "SMA"):
        np.testing.assert_allclose(m2[k], 100.0 * m1[k], rtol=1e-10)
    np.testing.assert_allclose(m2["VDV"], 10.0 * m1["VDV"], rtol=1e-10)


def test_classic_crest_factors(paper):
    m = qcar_gym.make_problem("paper").evaluate(np.array([paper.classic["lower"], paper.classic["upper"]]))
    assert m["CF"][0] == pytest.approx(3.26, abs=0.005)
    assert m["CF"][1] == pytest.approx(9.01, abs=0.005)


def test_transmitted_force_is_minus_mt_times_head_acceleration(paper):
    x = paper.classic["lower"]
    resp = simulate(paper, x[None], StepRoad().profile(paper.t, paper.h))
    z, v = resp.z[0], resp.v[0]
    f_links = paper.k_t * (z[0] - z[1]) + paper.c_t * (v[0] - v[1])
    np.testing.assert_allclose(resp.force[0], f_links, atol=1e-9 * np.abs(f_links).max())


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_force_frequency_response_limits(paper):
    X = np.array([paper.classic["lower"]])
    f_low = 1e-3
    H = force_frequency_response(paper, X, [f_low])[0, 0]
    # At low frequency everything follows the road: a_t = -w^2 z_r, so |F/Z_r| = m_t w^2.
    w = 2 * np.pi * f_low
    assert abs(H) == pytest.approx(paper.m_t * w**2, rel=1e-4)
    # Against scipy.signal's frequency response of the same state space (second method).
    from scipy import signal

    A, B = state_space(paper, X)
    sys = signal.StateSpace(A[0], B[0][:, None], -paper.m_t * A[0, 4][None, :], np.zeros((1, 1)))
    freqs = np.array([0.3, 1.0, 4.0, 12.0])
    _, Hs = signal.freqresp(sys, 2 * np.pi * freqs)
    np.testing.assert_allclose(force_frequency_response(paper, X, freqs)[0], Hs, rtol=1e-9)


def test_roads():
    t = np.linspace(0, 1, 1001)
    bump = BumpRoad(height=0.05, length=0.5, speed=5.0)  # crossed in 0.1 s
    z = bump.profile(t, 0.02)
    assert z.max() == pytest.approx(0.05)
    assert t[np.argmax(z)] == pytest.approx(0.05)
    assert np.all(z[t > 0.1 + 1e-9] == 0)
    iso = ISO8608Road(road_class="C", speed=20.0, seed=7)
    assert np.array_equal(iso.profile(t, 0.0), ISO8608Road(road_class="C", speed=20.0, seed=7).profile(t, 0.0))
    assert not np.allclose(iso.profile(t, 0.0), ISO8608Road(road_class="C", speed=20.0, seed=8).profile(t, 0.0))
    assert iso.profile(t, 0.0)[0] == pytest.approx(0.0, abs=1e-15)
    # Variance over a long distance vs the one-sided PSD G_d(n) = G0 (n / n0)^-2 summed over the waves' bins.
    # 10 km at 20 m/s, a sample every 0.4 m: over 100 wavelengths of the longest wave (1/n_min = 91 m); the
    # sample variance of 40 seeds lies within 0.4% of the sum (50 km: 0.1%), far inside the tolerance
    long_t = np.arange(0, 500.0, 0.02)
    zl = iso.profile(long_t, 0.0)
    dn = (iso.n_max - iso.n_min) / iso.n_waves
    n = iso.n_min + dn * (np.arange(iso.n_waves) + 0.5)
    expected = np.sum(256e-6 * (n / 0.1) ** -2 * dn)
    assert np.var(zl) == pytest.approx(expected, rel=0.1)
    # Class D has four times the PSD of class C: with the same seed (the same phases) every sample is twice as
    # large, so the variance ratio is 4 on any record (the first second here)
    zd = ISO8608Road(road_class="D", speed=20.0, seed=7).profile(t, 0.0)
    assert np.var(zd) / np.var(iso.profile(t, 0.0)) == pytest.approx(4.0, rel=1e-9)


def test_problem_on_other_roads_uses_their_response():
    prob = qcar_gym.make_problem("paper", road="bump", road_kwargs={"height": 0.03}, T=2.0)
    x = prob.classic["lower"]
    m = prob.metrics(x)
    resp = prob.response(x[None])  # a batch of one (one design alone gives 1-D series)
    assert resp.z_r.max() == pytest.approx(0.03, rel=1e-3)
    ref = response_metrics(resp, prob.params.dt)
    for k in METRICS:
        assert m[k][0] == pytest.approx(ref[k][0], rel=1e-8)


# ---- errors --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("field", ["m", "m_s", "m_u", "k_y", "c_t", "k_t", "h", "T", "dt"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf])
def test_invalid_physics_raises_naming_field(field, value):
    with pytest.raises(ValueError, match=field):
        make_params(**{field: value})


def test_invalid_grid_and_bounds():
    with pytest.raises(ValueError, match="dt must divide T"):
        make_params(T=1.0, dt=0.3)
    with pytest.raises(ValueError, match="shape"):
        make_params(bounds=[[1, 2]] * 3)
    with pytest.raises(ValueError, match="c_c"):
        make_params(bounds=[[1, 2], [5, 3], [1, 2], [1, 2]])
    with pytest.raises(ValueError, match="unknown parameter.*'mass'"):
        make_params(mass=3)
    with pytest.raises(ValueError, match="unknown preset"):
        make_params("nope")


def test_nothing_is_coerced():
    with pytest.raises(ValueError, match="m must be a positive finite number, got True"):
        make_params(m=True)
    with pytest.raises(ValueError, match="k_y"):
        make_params(k_y="160000")
    with pytest.raises(ValueError, match="dtype"):
        qcar_gym.make_problem().evaluate(["2500", "131.59", "16000", "980"])
    with pytest.raises(ValueError, match="seed"):
        ISO8608Road(seed=True)


def test_classic_suspension_must_lie_in_an_overridden_box():
    box = [[2500, 20000], [131.59, 1649.3], [8000, 12000], [490, 1470]]
    with pytest.raises(ValueError, match=r"k_s_classic=16000.0 is outside the bounds of k_s \[8000.0, 12000.0\]"):
        make_params(bounds=box)
    assert make_params(bounds=box, k_s_classic=10000.0).classic["lower"][2] == 10000.0


def test_evaluate_rejects_bad_designs():
    prob = qcar_gym.make_problem("paper")
    x = prob.classic["lower"]
    with pytest.raises(ValueError, match=r"shape"):
        prob.evaluate(np.ones((2, 3)))
    with pytest.raises(ValueError, match="c_s must be finite"):
        prob.evaluate(np.r_[x[:3], np.nan])
    with pytest.raises(ValueError, match=r"k_c=100.0 is outside the design box \[2500.0, 20000.0\]"):
        prob.evaluate(np.r_[100.0, x[1:]])
    with pytest.raises(ValueError, match="outside"):
        prob.evaluate(np.r_[x[:3], 1470.0001])
    with pytest.raises(ValueError, match="numeric"):
        as_designs([["a", "b", "c", "d"]])


def test_bad_roads_and_objectives():
    with pytest.raises(ValueError, match="unknown road"):
        make_road("gravel")
    with pytest.raises(ValueError, match="road_class"):
        ISO8608Road(road_class="Z")
    with pytest.raises(ValueError, match="allowed"):
        make_road("bump", width=3)
    with pytest.raises(ValueError, match="speed"):
        BumpRoad(speed=-1)
    with pytest.raises(ValueError, match="unknown objective"):
        qcar_gym.make_problem().objective("comfort")


def test_ill_conditioned_fallback_gives_the_same_metrics(paper, monkeypatch):
    """Designs above the eigenvalue-condition limit take the sampled-response path; force it for all."""
    import qcar_gym.metrics.road as road_metrics_module
    import qcar_gym.metrics.step as step_metrics_module

    X = random_designs(paper, 6, seed=13)
    p_short = paper.replace(T=1.0)
    z_r = BumpRoad().profile(p_short.t, p_short.h)
    fast_step = step_metrics(paper, X)
    fast_road = road_metrics_module.road_metrics(p_short, X, z_r)
    import qcar_gym.model.modes

    monkeypatch.setattr(qcar_gym.model.modes, "COND_LIMIT", 0.0)
    simulated = []

    def counting_simulate(params, designs, road):
        simulated.append(len(designs))
        return simulate(params, designs, road)

    monkeypatch.setattr(step_metrics_module, "simulate", counting_simulate)
    monkeypatch.setattr(road_metrics_module, "simulate", counting_simulate)
    slow_step = step_metrics(paper, X)
    slow_road = road_metrics_module.road_metrics(p_short, X, z_r)
    assert sum(simulated) == 2 * len(X)  # every design went through the sampled response, in both paths
    for k in METRICS:
        np.testing.assert_allclose(slow_step[k], fast_step[k], rtol=1e-6, err_msg=k)
        np.testing.assert_allclose(slow_road[k], fast_road[k], rtol=1e-8, err_msg=k)
