"""Figures that misled a new user (issue 21, item 4): axis labels with units, legends that name every marker and
cover no data, comfort-band labels clear of the points. Each figure is built (not saved) from tiny inputs and its
Figure / Axes objects are inspected on the Agg canvas."""

import dataclasses
import re
import types

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import qcar_gym  # noqa: E402
from qcar_gym.problems.base import Problem  # noqa: E402

#: A label that is a unit and nothing else: "[mm]", " [m/s^2] ".
BARE_UNIT = re.compile(r"^\s*\[[^\]]*\]\s*$")


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _scatter_points_px(ax) -> np.ndarray:
    """Display coordinates ``(n, 2)`` of every scatter point (collection offsets) of ``ax``."""
    pts = [c.get_offsets() for c in ax.collections if len(c.get_offsets())]
    return ax.transData.transform(np.concatenate(pts)) if pts else np.empty((0, 2))


def _line_points_px(ax) -> np.ndarray:
    """Display coordinates of every vertex of every line of ``ax`` (axhline/axvline included)."""
    pts = [ln.get_transform().transform(ln.get_xydata()) for ln in ax.lines if len(ln.get_xydata())]
    return np.concatenate(pts) if pts else np.empty((0, 2))


def _inside(points: np.ndarray, bbox) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    return (x >= bbox.x0) & (x <= bbox.x1) & (y >= bbox.y0) & (y <= bbox.y1)


# 1. price of robustness -------------------------------------------------------------------------------------------
def _fake_reference(self, objective=None):
    """Stand-in for the reference solves (seconds each): the centre of the box, value 1."""
    return types.SimpleNamespace(x=self.bounds.mean(axis=1), fun=1.0)


@pytest.mark.parametrize("objective", ["AW_seat", "SD_rms"])
def test_price_figure_labels_objective_with_unit_and_legends_infeasible_markers(objective, monkeypatch):
    from qcar_gym.problems.robust.price import price_of_robustness
    from qcar_gym.reports.robust import price_figure

    monkeypatch.setattr(Problem, "reference", _fake_reference)
    p = price_of_robustness(objective, masses=[60.0, 80.0, 100.0])
    base = qcar_gym.make_problem("ride")
    assert p.unit == base.units[base.metric_of(objective)]  # from the problem's metadata
    bad = np.array([True, False, True])
    feasible = {lab: np.ones(3, bool) for lab in p.designs}  # the nominal design fails at the outer masses
    p = dataclasses.replace(p, feasible={**feasible, "nominal": ~bad})
    fig = price_figure(p)
    ax, bx = fig.axes
    assert ax.get_ylabel() == f"{objective} [{p.unit}]"
    assert not BARE_UNIT.match(bx.get_ylabel()) and "[%]" in bx.get_ylabel()
    for a in (ax, bx):
        leg = a.get_legend()
        texts = [t.get_text() for t in leg.get_texts()]
        hits = [i for i, t in enumerate(texts) if "infeasible" in t]
        assert len(hits) == 1, texts  # one entry for the crosses
        handle = leg.legend_handles[hits[0]]
        assert handle.get_marker() == "x"
        crosses = [ln for ln in a.lines if ln.get_marker() == "x"]
        assert len(crosses) == 1 and np.array_equal(crosses[0].get_xdata(), p.masses[bad])


# 2. ride comfort vs rattle ----------------------------------------------------------------------------------------
def test_comfort_band_labels_cover_no_data_point():
    from qcar_gym.metrics.iso2631 import COMFORT_RANGES
    from qcar_gym.reports.ride_figures import comfort_vs_rattle_figure

    prob = qcar_gym.make_problem("ride")
    fig = comfort_vs_rattle_figure(prob, dict(prob.classic), seed=0, n_random=1500)
    (ax,) = fig.axes
    names = {name for _, _, name in COMFORT_RANGES}
    labels = [t for t in ax.texts if any(n in t.get_text() for n in names)]
    assert labels, [t.get_text() for t in ax.texts]
    fig.canvas.draw()
    points = _scatter_points_px(ax)
    assert points.shape[0] >= 1500
    top = max(c.get_zorder() for c in ax.collections)
    covering = {t.get_text(): int(_inside(points, t.get_window_extent()).sum()) for t in labels}
    assert not any(covering.values()), covering  # label -> points under it
    for t in labels:
        assert t.get_zorder() > top
        patch = t.get_bbox_patch()
        assert patch is not None and matplotlib.colors.same_color(patch.get_facecolor()[:3], "white")
    assert not BARE_UNIT.match(ax.get_xlabel()) and not BARE_UNIT.match(ax.get_ylabel())


# 3. MO fronts -------------------------------------------------------------------------------------------------------
def _mo_inputs():
    rng = np.random.default_rng(0)
    x = np.geomspace(0.1, 1.0, 40)
    front = np.c_[x, 1e-4 / x]
    finals = {}
    for name, scale in (("nsga2", 1.05), ("random", 1.3), ("cmaes", 1.15)):
        xs = np.sort(rng.uniform(0.1, 1.0, 20))
        finals[name] = np.c_[xs, scale * 1e-4 / xs * rng.uniform(1.0, 1.2, xs.size)]
    ts = np.unique(np.geomspace(10, 200, 12).round().astype(int))
    grow = np.log(ts) / np.log(ts[-1])
    hv = {k: np.clip(np.outer(rng.uniform(0.7, 1.0, 3), grow), 0.0, 1.0) for k in finals}
    landmarks = {"classic lower": np.array([0.5, 3e-4]), "classic upper": np.array([0.9, 1.5e-4]),
                 "HA optimum": np.array([0.1, 1e-3]), "SD optimum": np.array([1.0, 1e-4]),
                 "J_mixed optimum": np.array([0.3, 3.3e-4])}
    return front, finals, ts, hv, landmarks


def test_mo_front_legends_sit_outside_the_axes_and_cover_no_data():
    from experiments.report.mo import front_figure

    front, finals, ts, hv, landmarks = _mo_inputs()
    fig = front_figure("paper-HA-SD", front, finals, ts, hv, landmarks, ("HA [m²/s³]", "SD [m²·s]"))
    fig.canvas.draw()
    axes = fig.axes
    legends = [a.get_legend() for a in axes if a.get_legend() is not None]
    assert len(legends) == 2
    points = np.concatenate([_line_points_px(a) for a in axes])
    for leg in legends:
        bbox = leg.get_window_extent()
        assert not _inside(points, bbox).any()
        for a in axes:  # nor over any plotting area
            assert not bbox.overlaps(a.get_window_extent()), leg.get_texts()[0].get_text()
        fig_box = fig.bbox
        assert bbox.x0 >= fig_box.x0 and bbox.x1 <= fig_box.x1 and bbox.y0 >= fig_box.y0  # not cut off
    assert all(not BARE_UNIT.match(a.get_ylabel()) for a in axes)


# 4. amortised regret --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("problem, objective", [("ride", "AW_seat"), ("ride", "SD_rms"), ("paper", None)])
def test_amortised_regret_axis_has_the_objective_unit(problem, objective):
    from experiments.config.amortised import AmortisedSpec
    from experiments.report.amortised import regret_figure

    spec = AmortisedSpec(name="tiny", problem=problem, objective=objective, test_size=2, budget=4,
                         methods=("cmaes",), dataset_sizes=(1,))
    ev = np.array([2.0, 4.0])
    fig = regret_figure(spec, {"cmaes": (ev, np.array([1e-2, 1e-3]), np.array([1e-1, 1e-2]), np.ones(2))})
    (ax,) = fig.axes
    prob = qcar_gym.make_problem(problem)
    metric = prob.metric_of(prob.canonical(objective))
    # s - f* is an absolute regret (a difference of objective values), so it carries the objective's unit
    assert ax.get_ylabel().endswith(f"[{prob.units[metric]}]")
    assert metric in ax.get_ylabel() and "regret" in ax.get_ylabel()


# 5. env render --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("problem", ["paper", "ride"])
def test_render_axis_labels_name_their_quantity(problem):
    from qcar_gym.envs.render import design_figure

    prob = qcar_gym.make_problem(problem)
    fig = design_figure(prob, prob.bounds.mean(axis=1), 0.5, "J")
    labels = [a.get_ylabel() for a in fig.axes] + [a.get_xlabel() for a in fig.axes if a.get_xlabel()]
    assert all(not BARE_UNIT.match(s) for s in labels), labels
    assert fig.axes[0].get_ylabel().startswith("displacement") and "[mm]" in fig.axes[0].get_ylabel()
    assert "acceleration" in fig.axes[1].get_ylabel() or "accel." in fig.axes[1].get_ylabel()
