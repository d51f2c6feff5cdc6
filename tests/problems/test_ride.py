"""The "ride" problem: registry and contract, the exact stationary response against three independent methods,
constraints, the constrained reference optimum, bad input."""

import math

import numpy as np
import pytest

import qcar_gym
from qcar_gym.metrics.iso2631 import wk_response
from qcar_gym.model.state_space import IP, IS, IT, IU, state_space
from qcar_gym.model.params import make_params
from qcar_gym.references.solver import FEASIBILITY_MARGIN
from qcar_gym.model.roads import ISO8608_GD0
from qcar_gym.model.simulate import simulate
from qcar_gym.metrics.stationary import lyapunov_metrics, road_velocity_density, stationary_metrics
from tests.support.sampling import face_or_inside

METRICS = ("AW_seat", "AW_head", "HA_rms", "SMA_rms", "SD_rms", "TD_rms", "DTL")


@pytest.fixture(scope="module")
def prob():
    return qcar_gym.make_problem("ride")


def _random_designs(bounds, n, seed):
    return bounds[:, 0] + np.random.default_rng(seed).random((n, 4)) * np.ptp(bounds, axis=1)


# Registry and contract --------------------------------------------------------------------------
def test_registry_lists_and_builds_both_problems():
    assert {"paper", "ride"} <= set(qcar_gym.problem_names())
    # qcar_gym.Problem is the contract every problem is written to; the paper's class is qcar_gym.PaperProblem
    assert isinstance(qcar_gym.make_problem(), qcar_gym.PaperProblem)
    assert isinstance(qcar_gym.make_problem("ride"), qcar_gym.RideProblem)
    assert all(isinstance(qcar_gym.make_problem(n), qcar_gym.Problem) for n in ("paper", "ride"))
    paper = qcar_gym.make_problem("paper", road="bump", m=80.0)
    assert paper.params.m == 80.0 and paper.road.name == "bump"
    with pytest.raises(ValueError, match="unknown problem 'nope'.*paper.*ride"):
        qcar_gym.make_problem("nope")
    with pytest.raises(ValueError, match="already registered"):
        qcar_gym.register_problem("ride", lambda **kw: None)


def test_paper_problem_has_the_shared_contract():
    p = qcar_gym.make_problem("paper")
    assert p.constraint_names == () and p.constraints(p.classic["lower"]) == {}
    assert p.constraint_function() is None
    assert set(p.metric_names) == set(p.evaluate(p.classic["lower"]))
    X = np.array([p.classic["lower"], p.classic["upper"]])
    F = p.objectives(["HA", "mixed", "SD"])(X)
    m = p.evaluate(X)
    np.testing.assert_array_equal(F, np.column_stack([m["HA"], m["J_mixed"], m["SD"]]))
    with pytest.raises(ValueError, match="outside the design box"):
        p.constraints([1.0, 1.0, 1.0, 1.0])


def test_ride_contract(prob):
    assert prob.design_names == ("k_c", "c_c", "k_s", "c_s")
    np.testing.assert_array_equal(prob.bounds, qcar_gym.make_problem("paper").bounds)
    assert prob.metric_names == METRICS and prob.objective_names == METRICS
    assert prob.constraint_names == ("rattle", "road_holding")
    X = _random_designs(prob.bounds, 5, 0)
    m = prob.evaluate(X)
    assert tuple(m) == METRICS and all(v.shape == (5,) for v in m.values())
    g = prob.constraints(X)
    assert tuple(g) == ("rattle", "road_holding")
    np.testing.assert_allclose(g["rattle"], 3 * m["SD_rms"] - 0.035, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g["road_holding"], m["DTL"] - 1 / 3, rtol=0, atol=1e-15)
    G = prob.constraint_function()(X)
    assert G.shape == (5, 2)
    np.testing.assert_array_equal(G, np.column_stack([g["rattle"], g["road_holding"]]))
    for name in METRICS:
        np.testing.assert_array_equal(prob.objective(name)(X), m[name])
    np.testing.assert_array_equal(prob.objectives(["SD_rms", "AW_seat"])(X), np.column_stack([m["SD_rms"],
                                                                                            m["AW_seat"]]))
    assert prob.evaluate(X[0])["AW_seat"].shape == (1,)
    # returned arrays are the caller's: changing them changes nothing inside
    m["AW_seat"][:] = -1
    assert (prob.evaluate(X)["AW_seat"] > 0).all()
    # DTL is its definition
    p = prob.params
    np.testing.assert_allclose(m["DTL"], p.k_y * m["TD_rms"] / ((p.m + p.m_s + p.m_u) * 9.81), rtol=1e-15)
    assert isinstance(prob.fingerprint(), str) and prob.fingerprint() != qcar_gym.make_problem(
        "ride", road_class="D").fingerprint()
    assert prob.fingerprint() == qcar_gym.make_problem("ride").fingerprint()


def test_scenario_and_overrides_flow_through():
    p = qcar_gym.make_problem("ride", road_class="D", speed=15.0, m=80.0, s_max=0.05)
    assert (p.scenario.road_class, p.scenario.speed, p.scenario.s_max, p.params.m) == ("D", 15.0, 0.05, 80.0)
    x = p.classic["lower"]
    base = qcar_gym.make_problem("ride", m=80.0)
    # the response is linear in the road: RMS scale with sqrt(q), q proportional to G_d(n0) v
    ratio = math.sqrt(ISO8608_GD0["D"] * 15.0 / (ISO8608_GD0["C"] * 25.0))
    for k in ("AW_seat", "SD_rms", "TD_rms"):
        np.testing.assert_allclose(p.evaluate(x)[k], base.evaluate(x)[k] * ratio, rtol=1e-12)
    np.testing.assert_allclose(p.constraints(x)["rattle"], 3 * p.evaluate(x)["SD_rms"] - 0.05, atol=1e-15)


@pytest.mark.parametrize("kwargs, match", [
    ({"road_class": "Z"}, r"road_class must be one of \['A', .*'H'\].*'Z'"),
    ({"road_class": 3}, "road_class must be one of"),
    ({"speed": 0.0}, r"speed must be a finite number > 0 \[m/s\], got 0.0"),
    ({"speed": -5}, "speed must be"),
    ({"speed": float("nan")}, "speed must be"),
    ({"speed": float("inf")}, "speed must be"),
    ({"speed": "fast"}, "speed must be"),
    ({"s_max": 0.0}, r"s_max must be a finite number > 0 \[m\]"),
    ({"s_max": -0.01}, "s_max must be"),
    ({"wheelbase": 2.5}, r"unknown keyword\(s\) \['wheelbase'\].*allowed: \['road_class', 'speed', 's_max', 'm'"),
    ({"m": -1.0}, "m must be a positive finite number"),
])
def test_bad_scenario_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        qcar_gym.make_problem("ride", **kwargs)


def test_designs_outside_the_box_raise(prob):
    with pytest.raises(ValueError, match=r"k_s=30000.0 is outside the design box \[8000.0, 24000.0\]"):
        prob.evaluate([5000.0, 500.0, 30000.0, 1000.0])
    for call in (prob.constraints, prob.constraint_function(), prob.objective("AW_seat")):
        with pytest.raises(ValueError, match="outside the design box"):
            call([1.0, 500.0, 10000.0, 1000.0])
    with pytest.raises(ValueError, match="must be finite"):
        prob.evaluate([5000.0, np.nan, 10000.0, 1000.0])
    with pytest.raises(ValueError, match=r"unknown objective 'CF' .*AW_seat"):
        prob.objective("CF")


def test_comfort_labels_of_designs(prob):
    labels = prob.comfort(np.array([prob.classic["lower"], prob.classic["upper"]]))
    aw = prob.evaluate(np.array([prob.classic["lower"], prob.classic["upper"]]))["AW_seat"]
    for a, lab in zip(aw, labels):
        assert lab == qcar_gym.metrics.iso2631.comfort_labels(a) and lab


# The exact stationary response: three independent checks ----------------------------------------
def test_closed_form_matches_solve_continuous_lyapunov(prob):
    """(a) Modal closed form vs scipy's Bartels-Stewart solver on the real 24-state augmented system."""
    X = np.vstack([_random_designs(prob.bounds, 12, 3), prob.bounds[:, 0], prob.bounds[:, 1],
                   prob.classic["lower"], prob.classic["upper"]])
    q = prob.scenario.q
    fast = stationary_metrics(prob.params, X, q)
    slow = lyapunov_metrics(prob.params, X, q)
    for k in METRICS:
        np.testing.assert_allclose(fast[k], slow[k], rtol=1e-6, err_msg=k)


def _frequency_domain_rms(params, x, road_class, speed):
    """RMS of every metric as sqrt(int_0^inf |H(j 2 pi f)|^2 G(f) df), G(f) = G_d(n0) n0^2 v / f^2 the one-sided
    road displacement PSD, H from z_r in the ORIGINAL coordinates by a linear solve per frequency, and Wk from
    its section formulas (independent of both the modal algebra and the filter's state space). Simpson's rule in
    log f on [1e-4, 1e8] Hz (the integrand decays at least as f^2 below and 1/f above, in log measure)."""
    from scipy.integrate import simpson

    A, B = state_space(params, np.atleast_2d(x))
    A, B = A[0], B[0]
    u = np.linspace(np.log(1e-4), np.log(1e8), 60_001)
    f = np.exp(u)
    s = 2j * np.pi * f
    Xf = np.linalg.solve(s[:, None, None] * np.eye(8) - A, np.broadcast_to(B, (f.size, 8))[..., None])[..., 0]
    acc = s[:, None] * Xf[:, 4:]  # acceleration = s * velocity
    outs = {
        "AW_seat": wk_response(f) * acc[:, IP], "AW_head": wk_response(f) * acc[:, IT], "HA_rms": acc[:, IT],
        "SMA_rms": acc[:, IS], "SD_rms": Xf[:, IS] - Xf[:, IU], "TD_rms": Xf[:, IU] - 1.0,
    }
    G = ISO8608_GD0[road_class] * 0.1**2 * speed / f**2
    rms = {}
    for k, H in outs.items():
        y = np.abs(H) ** 2 * G * f  # d f = f d u
        rms[k] = math.sqrt(float(simpson(y, x=u)))
    rms["DTL"] = params.k_y * rms["TD_rms"] / ((params.m + params.m_s + params.m_u) * 9.81)
    return rms


@pytest.mark.parametrize("road_class, speed, design", [("C", 25.0, "lower"), ("E", 12.0, "upper"),
                                                       ("A", 40.0, "box_low")])
def test_closed_form_matches_frequency_domain_integral(road_class, speed, design):
    """(b) Closed form vs the numerical integral of |H(j 2 pi f)|^2 G(f), to 1e-6 relative."""
    params = make_params()
    x = params.bounds_array[:, 0] if design == "box_low" else params.classic[design]
    exact = stationary_metrics(params, x, road_velocity_density(road_class, speed))
    ref = _frequency_domain_rms(params, x, road_class, speed)
    for k in METRICS:
        assert abs(exact[k][0] / ref[k] - 1) < 1e-6, (k, exact[k][0], ref[k])


def _brownian_road(q, dt, n, seed):
    """ISO 8608 road as the sampled integral of white velocity of two-sided density q (increments N(0, q dt)):
    displacement PSD exactly proportional to 1/f^2, at every frequency the samples resolve."""
    rng = np.random.default_rng(seed)
    return np.concatenate([[0.0], np.cumsum(rng.standard_normal(n - 1) * math.sqrt(q * dt))])


def _sampled_check(T, dt, blocks, seed, max_rel_err):
    prob = qcar_gym.make_problem("ride", T=T, dt=dt)
    X = np.array([prob.classic["lower"], prob.classic["upper"]])
    exact = prob.evaluate(X)
    z_r = _brownian_road(prob.scenario.q, dt, prob.params.t.size, seed)
    from qcar_gym.metrics.weighted import weighted_response

    wr = weighted_response(prob.params, X, z_r)
    r = wr.response
    signals = {"AW_seat": wr.aw_seat, "AW_head": wr.aw_head, "HA_rms": r.a_t, "SMA_rms": r.a_s,
               "SD_rms": r.suspension_deflection, "TD_rms": r.tyre_deflection}
    keep = r.t >= 5.0  # drop the start-up transient (slowest time constant ~0.4 s, the Wk high-pass)
    for k, sig in signals.items():
        y2 = sig[:, keep] ** 2
        m = y2.shape[1] // blocks * blocks
        means = y2[:, :m].reshape(2, blocks, -1).mean(axis=2)  # batch means: the statistical error
        est, err = means.mean(axis=1), means.std(axis=1, ddof=1) / math.sqrt(blocks)
        assert (np.abs(est - exact[k] ** 2) <= 4 * err).all(), (k, est, exact[k] ** 2, err)
        assert (err < max_rel_err * est).all(), (k, err / est)  # the check has teeth


@pytest.mark.slow  # ~1 CPU-s; the default suite checks the closed form against the frequency-domain integral above
def test_closed_form_matches_a_long_sampled_road():
    """(c) A sampled ISO 8608 road (class C, 25 m/s, Brownian profile) through the exact sampled simulator with
    the exact Wk weighting: mean squares within 4 standard errors (batch means) of the closed form. 65 s at
    1 ms (the first-order hold is exact for this piecewise-linear road at any step; the slow case runs 0.25 ms);
    the first 5 s are dropped."""
    _sampled_check(T=65.0, dt=1e-3, blocks=20, seed=7, max_rel_err=0.15)


@pytest.mark.slow
def test_closed_form_matches_a_very_long_sampled_road_slow():
    _sampled_check(T=605.0, dt=2.5e-4, blocks=40, seed=8, max_rel_err=0.05)


def test_design_metrics_do_not_depend_on_batch_neighbours(prob):
    X = _random_designs(prob.bounds, 200, 11)
    full = prob.evaluate(X)
    for i in (0, 57, 199):
        alone = prob.evaluate(X[i])
        pair = prob.evaluate(X[[i, (i + 1) % 200]])
        for k in METRICS:
            assert abs(alone[k][0] / full[k][i] - 1) <= 1e-12
            assert abs(pair[k][0] / full[k][i] - 1) <= 1e-12


# The constrained reference optimum ---------------------------------------------------------------
# 10 000 designs by default (about 1 700 feasible, the best within 0.5 %); 30 000 with -m slow (about 5 200, 0.4 %)
@pytest.mark.parametrize("n", [10_000, pytest.param(30_000, marks=pytest.mark.slow)])
def test_reference_is_feasible_and_not_beaten_by_dense_feasible_sampling(prob, n):
    best = prob.reference("AW_seat")
    g = prob.constraints(best.x)
    assert all(v[0] <= 0 for v in g.values())
    assert prob.evaluate(best.x)["AW_seat"][0] == pytest.approx(best.fun, rel=1e-15)
    # Optima of box problems often sit on faces: each coordinate is at its lower bound, its upper bound or
    # uniform inside with probability 1/3 each (nothing here knows where the reference is).
    X = face_or_inside(prob.bounds, n, np.random.default_rng(21))
    m, g = prob.evaluate(X), prob.constraints(X)
    ok = (g["rattle"] <= 0) & (g["road_holding"] <= 0)
    sampled = m["AW_seat"][ok].min()
    assert ok.sum() > 1000
    assert best.fun <= sampled * (1 + 1e-9)
    assert sampled <= best.fun * 1.01  # the sample comes close: the comparison is meaningful
    # the optimum sits on the rattle constraint (unconstrained, softer is better for comfort)
    assert g["rattle"][ok].min() < 0 and abs(prob.constraints(best.x)["rattle"][0]) < 1e-9
    # ... inside by the solver's margin, so another machine's rounding cannot make it infeasible
    assert (prob.constraint_function()(best.x) <= -FEASIBILITY_MARGIN).all()


@pytest.mark.slow  # 12 conditions x (an 11^4 and a 9^4 solve): ~12 CPU-s
def test_reference_grid_of_9_agrees_with_a_grid_of_11():
    """The solver's 9^4 grid against a finer 11^4 one (version 1's): the same feasibility and optimum to 1e-9."""
    space = qcar_gym.condition_space("ride")
    conds = space.sample(np.random.default_rng(909), 12)
    for i, key in zip(range(12), ["AW_seat", "SD_rms", "AW_head", "HA_rms"] * 3):
        p = qcar_gym.make_problem("ride", **space.row(conds, i))
        got = {}
        for grid in (9, 11):
            try:
                got[grid] = p.solve_reference(key, grid=grid).fun
            except ValueError as err:
                assert "no feasible design" in str(err)
                got[grid] = None
        assert (got[9] is None) == (got[11] is None), (space.row(conds, i), key)
        if got[9] is not None:
            assert got[9] == pytest.approx(got[11], rel=1e-9), (space.row(conds, i), key)


@pytest.mark.parametrize("n", [5_000, pytest.param(20_000, marks=pytest.mark.slow)])
def test_reference_local_polish_cannot_improve(prob, n):
    """Around the reference, no feasible point of a fine local random cloud is better by more than 1e-6."""
    best = prob.reference("AW_seat")
    span = np.ptp(prob.bounds, axis=1)
    rng = np.random.default_rng(5)
    X = best.x + (rng.random((n, 4)) - 0.5) * 2e-3 * span
    X = np.clip(X, prob.bounds[:, 0], prob.bounds[:, 1])
    f, g = prob.objective("AW_seat")(X), prob.constraint_function()(X)
    ok = (g <= 0).all(axis=1)
    assert ok.any() and f[ok].min() >= best.fun * (1 - 1e-6)


def test_reference_is_memoised_and_deterministic(prob):
    a = prob.reference("SD_rms")
    assert qcar_gym.make_problem("ride").reference("SD_rms") is a
    b = prob.solve_reference("SD_rms")
    np.testing.assert_array_equal(a.x, b.x)
    assert (prob.constraint_function()(a.x) <= 0).all()


def test_variances_are_linear_in_the_road_density(prob):
    """What the kept grids rely on: at another road class and speed (the same parameters) every metric equals
    the Lyapunov solution at that density, and the variances scale with q (metrics with sqrt(q))."""
    X = _random_designs(prob.bounds, 5, 4)
    q1 = prob.scenario.q
    q2 = road_velocity_density("A", 11.0)
    a, b = stationary_metrics(prob.params, X, q1), stationary_metrics(prob.params, X, q2)
    slow = lyapunov_metrics(prob.params, X, q2)
    for k in METRICS:
        np.testing.assert_allclose(b[k], slow[k], rtol=1e-6)
        np.testing.assert_allclose(b[k] / a[k], math.sqrt(q2 / q1), rtol=1e-12)


def test_kept_grid_serves_every_road_and_equals_a_fresh_evaluation(monkeypatch):
    """The solver's and the penalty rule's grids are evaluated once per parameter set (driver mass included):
    a second road and speed at the same mass evaluates no grid design again, and what it serves equals the same
    designs evaluated outside the grid (another batch, so no kept values) to 1e-12; the caller cannot write
    into what is kept."""
    import qcar_gym.model.modes as modes_module
    import qcar_gym.metrics.stationary as st
    from qcar_gym.problems.penalty import penalty_designs
    from qcar_gym.problems.ride.problem import CACHED_GRIDS, clear_grid_cache

    assert CACHED_GRIDS == (9, 7)
    clear_grid_cache()
    rows = []  # designs per modal decomposition (the stationary evaluator's chunks)
    real = modes_module.modes
    monkeypatch.setattr(st, "modes", lambda params, X, m=None, **kw: rows.append(len(X)) or real(params, X, m, **kw))
    first = qcar_gym.make_problem("ride", m=72.0, road_class="B", speed=15.0)
    first.evaluate(penalty_designs(first.bounds, 9))  # the solver's grid (as a solve's first call sees it)
    assert sum(rows) == 9**4  # each grid design once (in chunks of the stationary evaluator)
    rows.clear()
    other = first.with_conditions(road_class="A", speed=30.0)
    other.solve_reference("AW_seat")  # another road at that mass: the polish alone, no grid design evaluated
    assert rows and max(rows) < 7**4
    rows.clear()
    grid = penalty_designs(other.bounds)
    kept = other.evaluate(grid)
    other.evaluate(penalty_designs(other.bounds, 9))
    assert sum(rows) == 7**4  # the 9^4 grid was kept; the 7^4 one is evaluated once
    kept_again = other.evaluate(grid)
    assert sum(rows) == 7**4
    fresh = other.evaluate(np.vstack([grid, grid[:1]]))  # not a kept grid: evaluated
    assert sum(rows) == 2 * 7**4 + 1
    q = other.scenario.q
    direct = stationary_metrics(other.params, grid, q)
    for k in METRICS:
        np.testing.assert_allclose(kept[k], fresh[k][:-1], rtol=1e-12)
        np.testing.assert_allclose(kept[k], direct[k], rtol=1e-12)
    kept["AW_seat"][:] = -1.0  # a copy: what is kept is unchanged
    np.testing.assert_array_equal(other.evaluate(grid)["AW_seat"], kept_again["AW_seat"])


def test_no_feasible_design_raises():
    p = qcar_gym.make_problem("ride", road_class="H")
    with pytest.raises(qcar_gym.NoFeasibleDesign, match="no feasible design"):
        p.reference("AW_seat")


def test_ill_conditioned_fallback_gives_the_same_numbers(prob, monkeypatch):
    """Designs past the eigenvector condition limit go to solve_continuous_lyapunov: forcing every design there
    (limit 0) changes nothing beyond 1e-6, and only the flagged rows are recomputed."""
    import qcar_gym.metrics.stationary as st

    X = _random_designs(prob.bounds, 6, 9)
    q = prob.scenario.q
    closed = st.stationary_metrics(prob.params, X, q)
    monkeypatch.setattr(st, "COND_LIMIT", 0.0)
    forced = st.stationary_metrics(prob.params, X, q)
    for k in METRICS:
        np.testing.assert_allclose(forced[k], closed[k], rtol=1e-6)
        assert not np.array_equal(forced[k], closed[k])  # it did take the other path
