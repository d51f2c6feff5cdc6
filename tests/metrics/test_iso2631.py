"""ISO 2631-1 Wk weighting: gain against independent values, the sampled filter, VDV/MTVV, comfort labels."""

import math

import numpy as np
import pytest

from qcar_gym.metrics import iso2631
from qcar_gym.metrics.iso2631 import comfort_labels, vibration_metrics, wk_filter_sampled, wk_gain

# ISO 2631-1:1997 Table 3, Wk column (factor x 1000), as printed in the standard (3 significant digits).
ISO_TABLE_WK = {
    0.1: 31.2, 0.125: 48.6, 0.16: 79.0, 0.2: 121, 0.25: 182, 0.315: 263, 0.4: 352, 0.5: 418, 0.63: 459,
    0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531, 2.5: 631, 3.15: 804, 4.0: 967, 5.0: 1039, 6.3: 1054,
    8.0: 1036, 10.0: 988, 12.5: 902, 16.0: 768, 20.0: 636, 25.0: 513, 31.5: 405, 40.0: 314, 50.0: 246,
    63.0: 186, 80.0: 132, 100.0: 88.7,
}


def test_wk_gain_matches_the_standards_table():
    """The gain reproduces the standard's printed Wk table to its rounding (the table's own last digit; the
    third-octave band centres are the nominal ones, so allow 1.5 units of the last printed digit)."""
    f = np.array(sorted(ISO_TABLE_WK))
    got = 1000.0 * wk_gain(f)
    for fi, g in zip(f, got):
        tab = ISO_TABLE_WK[fi]
        ulp = 0.1 if tab < 100 else 1.0
        assert abs(g - tab) <= 1.5 * ulp, (fi, g, tab)


def test_wk_asymptotes():
    """Low end: H_h ~ s^2 / w1^2 and H_s -> (w5/w6)^2, so |Wk| ~ (w/w1)^2 (w5/w6)^2 (+40 dB/decade).
    High end: H_l ~ w2^2 / s^2, H_t ~ w4^2 / (w3 s), H_s -> 1: |Wk| ~ w2^2 w4^2 / (w3 w^3) (-60 dB/decade)."""
    w1, w2, w3, w4 = (2 * math.pi * f for f in (0.4, 100.0, 12.5, 12.5))
    w5, w6 = 2 * math.pi * 2.37, 2 * math.pi * 3.35
    f_lo = np.array([1e-5, 1e-4])
    np.testing.assert_allclose(wk_gain(f_lo), (2 * np.pi * f_lo / w1) ** 2 * (w5 / w6) ** 2, rtol=1e-3)
    f_hi = np.array([1e5, 1e6])
    w = 2 * np.pi * f_hi
    np.testing.assert_allclose(wk_gain(f_hi), w2**2 * w4**2 / (w3 * w**3), rtol=1e-2)
    # slopes between the two points of each pair, in dB/decade
    assert abs(20 * np.log10(wk_gain(1e-4) / wk_gain(1e-5)) - 40) < 1e-3
    assert abs(20 * np.log10(wk_gain(1e6) / wk_gain(1e5)) + 60) < 1e-3


def test_sections_at_their_corners_and_their_product():
    """Each state-space section against values worked out by hand from its formula: |H_h(j w1)| = Q1,
    |H_l(j w2)| = Q2, H_t(j w4) = (1 + j) / (j / Q4) (w3 = w4), |H_s(0)| = (w5/w6)^2, |H_s(j inf)| = 1; and the
    8-state series realisation equals the product formula of wk_gain at many frequencies."""
    h_h, h_l, h_t, h_s = iso2631.wk_sections()
    w1, w2, w4 = 2 * math.pi * 0.4, 2 * math.pi * 100.0, 2 * math.pi * 12.5
    assert abs(abs(h_h.transfer(1j * w1)[0]) - 1 / math.sqrt(2)) < 1e-12
    assert abs(abs(h_l.transfer(1j * w2)[0]) - 1 / math.sqrt(2)) < 1e-12
    assert abs(h_t.transfer(1j * w4)[0] - (1 + 1j) / (1j / 0.63)) < 1e-12
    assert abs(h_s.transfer(0.0)[0] - (2.37 / 3.35) ** 2) < 1e-12
    assert abs(abs(h_s.transfer(1j * 1e9)[0]) - 1) < 1e-6
    f = np.geomspace(0.01, 1000, 200)
    ss = iso2631.wk_state_space()
    np.testing.assert_allclose(np.abs(ss.transfer(2j * np.pi * f)), wk_gain(f), rtol=1e-12)
    assert ss.d == 0.0


def test_sampled_filter_steady_sine_has_the_wk_gain():
    """A 4 Hz and a 20 Hz sine through the exact sampled filter: after the transient, the output amplitude is
    |Wk| (first-order hold of a sine at 1 ms is exact to (w dt)^2 / 8 ~ 2e-3 at 20 Hz)."""
    dt = 1e-3
    t = np.arange(0, 12.0 + dt / 2, dt)
    for f in (4.0, 20.0):
        y = wk_filter_sampled(np.sin(2 * np.pi * f * t), dt)
        tail = y[t > 8.0]
        assert abs(np.abs(tail).max() / wk_gain(f) - 1) < 3e-3


def test_sampled_filter_is_linear_and_batched():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((3, 500))
    both = wk_filter_sampled(a, 1e-3)
    np.testing.assert_allclose(both[1], wk_filter_sampled(a[1], 1e-3), rtol=0, atol=1e-13)
    np.testing.assert_allclose(wk_filter_sampled(a[0] + 2 * a[2], 1e-3), both[0] + 2 * both[2], atol=1e-12)


def test_vibration_metrics_of_a_sine():
    """Sine of amplitude A over whole periods: RMS A/sqrt2, int a^4 = 3 A^4 T / 8, every 1 s window RMS A/sqrt2."""
    dt, T, A = 1e-3, 4.0, 2.0
    t = np.arange(0, T + dt / 2, dt)
    m = vibration_metrics(A * np.sin(2 * np.pi * 5 * t), dt)
    assert abs(m["AW"] - A / math.sqrt(2)) < 1e-6
    assert abs(m["VDV"] - (3 * A**4 * T / 8) ** 0.25) < 1e-6
    assert abs(m["MTVV"] - A / math.sqrt(2)) < 1e-6
    # a 0.5 s burst inside 4 s of zeros: MTVV sees it over a 1 s window, AW over 4 s
    a = np.where((t > 1) & (t <= 1.5), 1.0, 0.0)
    m = vibration_metrics(a, dt)
    assert abs(m["MTVV"] - math.sqrt(0.5)) < 2e-3 and abs(m["AW"] - math.sqrt(0.5 / 4)) < 2e-3


def test_comfort_labels_overlap_as_annex_c():
    assert comfort_labels(0.2) == ("not uncomfortable",)
    assert comfort_labels(0.315) == ("a little uncomfortable",)
    assert comfort_labels(0.55) == ("a little uncomfortable", "fairly uncomfortable")
    assert comfort_labels(0.9) == ("fairly uncomfortable", "uncomfortable")
    assert comfort_labels(1.3) == ("uncomfortable", "very uncomfortable")
    assert comfort_labels(2.2) == ("very uncomfortable", "extremely uncomfortable")
    assert comfort_labels(3.0) == ("extremely uncomfortable",)


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.3", True])
def test_comfort_labels_reject_bad_values(bad):
    with pytest.raises(ValueError, match="aw"):
        comfort_labels(bad)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="f must be finite"):
        wk_gain([1.0, -1.0])
    with pytest.raises(ValueError, match="dt"):
        wk_filter_sampled(np.zeros(10), 0.0)
    with pytest.raises(ValueError, match="window"):
        vibration_metrics(np.zeros(100), 1e-3)  # 0.099 s record, 1 s window


def test_weighted_response_of_the_model():
    """The filter appended to the model: its model part is exactly the sampled simulator's response, and the
    weighted seat acceleration agrees with the sampled filter run on that acceleration (the two differ only in
    what is taken linear between samples: the road or the acceleration; at 0.2 ms that is < 1e-4 of the peak)."""
    import qcar_gym
    from qcar_gym.model.simulate import simulate

    prob = qcar_gym.make_problem("paper", road="bump", T=2.0, dt=2e-4)
    X = np.array([prob.classic["lower"], prob.classic["upper"]])
    wr = prob.weighted_response(X)
    ref = simulate(prob.params, X, prob.road.profile(prob.params.t, prob.params.h))
    np.testing.assert_allclose(wr.response.a, ref.a, rtol=0, atol=1e-10 * np.abs(ref.a).max())
    np.testing.assert_allclose(wr.response.z, ref.z, rtol=0, atol=1e-12 * np.abs(ref.z).max())
    for aw, a in ((wr.aw_seat, wr.a_seat), (wr.aw_head, wr.response.a_t)):
        other = wk_filter_sampled(a, prob.params.dt)
        assert np.abs(aw - other).max() < 1e-4 * np.abs(aw).max()
    m = wr.metrics()
    assert set(m) == {f"{k}_{w}" for k in ("AW", "VDV", "MTVV") for w in ("seat", "head")}
    assert (m["MTVV_seat"] >= m["AW_seat"]).all()  # a 1 s window of a 2 s record holds at least the mean


def test_ride_response_is_seeded():
    import qcar_gym

    prob = qcar_gym.make_problem("ride", T=3.0)
    a = prob.response(prob.classic["lower"], seed=1)
    b = prob.response(prob.classic["lower"], seed=1)
    c = prob.response(prob.classic["lower"], seed=2)
    np.testing.assert_array_equal(a.aw_seat, b.aw_seat)
    assert not np.array_equal(a.aw_seat, c.aw_seat)
    assert a.aw_seat.shape == (1, prob.params.t.size)
