"""Hypervolume and IGD+ of the MO report against hand computations."""

import numpy as np
import pytest

from experiments.report.mo import checkpoints, hypervolume, igd_plus, indicator_curves, normalise


def test_hypervolume_hand_case():
    # two points, reference (1.1, 1.1): union of [0.2, 1.1] x [0.6, 1.1] (0.45) and [0.5, 1.1] x [0.3, 1.1]
    # (0.48) minus their overlap [0.5, 1.1] x [0.6, 1.1] (0.30): 0.63
    Z = np.array([[0.2, 0.6], [0.5, 0.3]])
    assert hypervolume(Z) == pytest.approx(0.63, abs=1e-12)
    # a dominated point and one beyond the reference point add nothing
    assert hypervolume(np.vstack([Z, [0.6, 0.7], [1.2, 0.0]])) == pytest.approx(0.63, abs=1e-12)
    assert hypervolume(np.array([[1.5, 1.5]])) == 0.0
    assert hypervolume(np.array([[0.0, 0.0]]), ref=(1.0, 2.0)) == pytest.approx(2.0)


def test_igd_plus_hand_case():
    R = np.array([[0.0, 1.0], [1.0, 0.0]])
    # d+(r, z) = sqrt(sum max(z - r, 0)^2): (0.5, 0.5) is 0.5 from both reference points
    assert igd_plus(np.array([[0.5, 0.5]]), R) == pytest.approx(0.5)
    # (0, 1) is on the first reference point and 1 above the second in f2: mean 0.5
    assert igd_plus(np.array([[0.0, 1.0]]), R) == pytest.approx(0.5)
    # a set containing the reference set has IGD+ 0
    assert igd_plus(np.vstack([R, [0.7, 0.7]]), R) == pytest.approx(0.0)


def test_indicator_curves_of_the_reference_itself():
    t = np.linspace(0, 1, 21)
    F = np.column_stack([t, 1 - np.sqrt(t)]) * [2.0, 3.0] + [1.0, 5.0]  # a front in physical units
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    Z = normalise(F, ideal, nadir)
    assert Z.min() == 0.0 and Z.max() == 1.0
    hv, igd = indicator_curves(F[::-1], Z, ideal, nadir, np.array([1, 21]))
    assert hv[-1] == pytest.approx(1.0) and igd[-1] == pytest.approx(0.0, abs=1e-15)
    assert hv[0] < 1.0 and igd[0] > 0.0


def test_checkpoints():
    ts = checkpoints(2000)
    assert ts[0] == 10 and ts[-1] == 2000 and np.all(np.diff(ts) > 0)
    assert checkpoints(5).tolist()[-1] == 5
