"""Report statistics: Holm correction, bootstrap CIs of medians, mean ranks and the aggregated ECDF."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.report import stats, tables
from experiments.report.stats import MethodRuns, bootstrap_median_ci, holm, mean_ranks


def test_holm_against_a_hand_computed_example():
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> running max 0.06
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # capped at 1 and monotone in the sorted order; nan ignored (m = 2)
    np.testing.assert_allclose(holm([0.6, 0.9]), [1.0, 1.0])
    out = holm([np.nan, 0.2, 0.5])
    assert np.isnan(out[0]) and out[1:].tolist() == pytest.approx([0.4, 0.5])
    assert holm([]).size == 0
    # Holm rejects what Bonferroni rejects, and the smallest p gets exactly the Bonferroni factor
    p = np.array([0.001, 0.012, 0.02, 0.3])
    assert holm(p)[0] == pytest.approx(0.004) and np.all(holm(p) <= np.minimum(1, 4 * p))


def test_bootstrap_ci_contains_the_median_and_shrinks_with_n():
    rng = np.random.default_rng(0)
    small = rng.lognormal(size=10)
    large = rng.lognormal(size=1000)
    med_s, lo_s, hi_s = bootstrap_median_ci(small)
    med_l, lo_l, hi_l = bootstrap_median_ci(large)
    assert med_s == np.median(small) and lo_s <= med_s <= hi_s
    assert lo_l <= med_l <= hi_l
    assert (hi_l - lo_l) < 0.5 * (hi_s - lo_s)  # ~1/sqrt(n): 10x the runs, about 1/3 the width
    assert bootstrap_median_ci(small) == (med_s, lo_s, hi_s)  # seeded: the report is reproducible
    assert bootstrap_median_ci([3.0]) == (3.0, 3.0, 3.0)
    # coverage of the true median (1 for the lognormal) over repeated samples is near the nominal 95 %
    hits = sum(lo <= 1.0 <= hi for lo, hi in (bootstrap_median_ci(rng.lognormal(size=40), n_boot=400,
                                                                    rng=rng)[1:] for _ in range(200)))
    assert 0.85 <= hits / 200 <= 1.0
    with pytest.raises(ValueError, match="level=1.5"):
        bootstrap_median_ci(small, level=1.5)
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap_median_ci([])


def _mr(name, finals, budget=4):
    finals = np.asarray(finals, dtype=float)
    gaps = np.repeat(finals[:, None], budget, axis=1)
    return MethodRuns(name=name, gaps=gaps, nfev=np.full(finals.size, budget), final_gap=finals,
                      best_f=finals, best_x=np.zeros((finals.size, 4)), wall_s=np.zeros(finals.size))


def test_mean_ranks_and_aggregated_ecdf_by_hand():
    runs = {"p1": {"a": _mr("a", [1.0, 2.0]), "b": _mr("b", [0.1, 0.2]), "c": _mr("c", [1.5, 1.5])},
            "p2": {"a": _mr("a", [0.0, 0.0]), "b": _mr("b", [0.0, 0.0])}}
    mr = mean_ranks(runs)
    # p1 medians a 1.5, b 0.15, c 1.5 -> ranks a 2.5, b 1, c 2.5; p2 tie a, b -> 1.5 each
    assert mr["a"] == (pytest.approx(2.0), {"p1": 2.5, "p2": 1.5})
    assert mr["b"][0] == pytest.approx(1.25) and mr["c"] == (2.5, {"p1": 2.5})
    table = tables.mean_rank_table(runs)
    assert table.index("| b |") < table.index("| a |") < table.index("| c |")
    agg = stats.aggregated_ecdf(runs, "a")
    expected = (stats.ecdf(runs["p1"]["a"].gaps) + stats.ecdf(runs["p2"]["a"].gaps)) / 2
    np.testing.assert_allclose(agg, expected)
    assert stats.aggregated_ecdf(runs, "zzz") is None


def test_rank_sum_table_shows_holm_adjusted_values():
    runs = {"a": _mr("a", np.arange(8.0)), "b": _mr("b", np.arange(8.0) + 100), "c": _mr("c", np.arange(8.0) + 0.5)}
    text = tables.rank_sum_table(runs)
    p_ab = stats.rank_sum(runs["a"].final_gap, runs["b"].final_gap)
    p_ac = stats.rank_sum(runs["a"].final_gap, runs["c"].final_gap)
    p_bc = stats.rank_sum(runs["b"].final_gap, runs["c"].final_gap)
    adj = holm([p_ab, p_ac, p_bc])
    assert f"{p_ab:.2g} ({adj[0]:.2g})" in text and f"{p_ac:.2g} ({adj[1]:.2g})" in text


def test_report_has_ci_holm_and_aggregate_sections(tmp_path, capsys):
    """Also the one test of the single-objective report WITH its figures (``qcar report`` draws them by default;
    the other sweep tests pass ``--no-figures``): each problem's convergence and ECDF plots and the aggregate ECDF
    are PNG files linked from report.md."""
    from experiments.config import config_from_dict
    from tests.support import sweep as runner
    from qcar_gym.cli import main as qcar_main

    out = tmp_path / "out"
    config = config_from_dict({
        "experiment": {"budget": 30, "seeds": 2, "out": str(out)},
        "problems": [{"objective": "SD"}],
        "optimizers": [{"name": "random"}, {"name": "multistart"}],
    })
    runner.run_sweep(config, progress=False)
    assert qcar_main(["report", str(out)]) == 0
    assert str(out / "report.md") in capsys.readouterr().out
    text = (out / "report.md").read_text()
    for needle in ("bootstrap confidence interval", "Holm-adjusted", "## Aggregate over problems", "mean rank"):
        assert needle in text
    pngs = ("SD-convergence.png", "SD-ecdf.png", "aggregate-ecdf.png")
    assert sorted(p.name for p in out.glob("*.png")) == sorted(pngs)
    for png in pngs:
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({png})" in text
