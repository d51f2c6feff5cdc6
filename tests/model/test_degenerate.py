"""Degenerate or unresolved problems are refused when built; a non-finite metric raises (issue 10)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import qcar_gym
import qcar_gym.problems.paper.problem as problem_module
from qcar_gym.model.resolution import SAMPLES_PER_PERIOD, modal_extremes


@pytest.mark.parametrize("kwargs, match", [
    (dict(road="bump", road_kwargs={"length": 0.004, "speed": 5.0}), "bump"),  # crossed in 0.8 ms < dt
    (dict(road="bump", road_kwargs={"length": 0.02, "speed": 5.0}), "bump"),  # 4 samples: under 5 dt
    (dict(road="iso8608", road_kwargs={"speed": 60.0, "seed": 0}), "ISO 8608"),  # 170 Hz waves at 1 kHz
    (dict(m=1e-300), "dt=0.001"),
    (dict(k_y=1e300), "dt=0.001"),
    (dict(m_u=1e-9), "fastest mode"),
    (dict(dt=0.02), "fastest mode"),
    (dict(T=1e-12, dt=1e-13), "T=1e-12"),
    (dict(T=1.0), "slowest mode"),
])
def test_unresolved_problems_are_refused_when_built(kwargs, match):
    with pytest.raises(ValueError, match=match):
        qcar_gym.make_problem("paper", **kwargs)


def test_bounds_follow_from_the_eigenvalues():
    """The refusal thresholds are the documented ones, checked against an independent eigen-solve."""
    prob = qcar_gym.make_problem("paper")
    p = prob.params
    corners = np.array(list(itertools.product(*p.bounds)))
    from qcar_gym.model.state_space import state_space

    lam = np.concatenate([np.linalg.eigvals(A) for A in state_space(p, corners)[0]])
    fastest, slowest = modal_extremes(p)
    assert fastest == pytest.approx(np.abs(lam).max(), rel=1e-12)
    assert slowest == pytest.approx(np.abs(lam.real).min(), rel=1e-12)
    # the largest accepted dt and the shortest accepted T, from those eigenvalues
    dt_max = 2 * math.pi / SAMPLES_PER_PERIOD / fastest
    tau = 1.0 / slowest
    assert p.dt < dt_max / 5 and p.T > 2 * tau
    qcar_gym.make_problem("paper", T=round(tau + 0.01, 2))  # just above: accepted
    with pytest.raises(ValueError, match="slowest"):
        qcar_gym.make_problem("paper", T=round(tau - 0.01, 2))


def test_a_non_finite_metric_names_the_design_and_the_metric(monkeypatch):
    prob = qcar_gym.make_problem("paper")
    real = problem_module.step_metrics
    broken_metric = ["VDV"]

    def broken(params, X, h=None, m_rows=None, **kw):
        m = real(params, X, h, m_rows, **kw)
        if broken_metric[0] in m:
            m[broken_metric[0]][1] = np.nan
        return m

    monkeypatch.setattr(problem_module, "step_metrics", broken)
    X = np.array([prob.classic["lower"], prob.classic["upper"]])
    with pytest.raises(ValueError, match=r"metric VDV of design 1 .*'k_c': 20000.0.* is not finite"):
        prob.evaluate(X)
    # any objective: every metric of the evaluation is checked once for all (VDV is now computed only when asked
    # for, so the metric broken here is one the HA objective's evaluation computes beside HA)
    broken_metric[0] = "SD"
    with pytest.raises(ValueError, match="metric SD of design 1"):
        prob.objective("HA")(X)
