"""Saving figures: atomic_savefig skips matplotlib's extra pre-draw after tight_layout without changing a byte."""

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.layout_engine import PlaceHolderLayoutEngine  # noqa: E402

from qcar_gym.utils.fileio import atomic_savefig  # noqa: E402


def _figure():
    fig, ax = plt.subplots(figsize=(4, 3), dpi=80)
    ax.semilogy([1, 2, 3], [1e-3, 1.0, 1e3], label="step input $z_r$")
    ax.set(xlabel="time [s]", ylabel="[m]", title="a log axis, mathtext and a legend")
    ax.legend()
    fig.tight_layout()
    return fig


def test_a_figure_saved_after_tight_layout_has_the_bytes_of_matplotlibs_own_savefig(tmp_path):
    fig = _figure()
    assert isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine)  # what makes savefig draw twice
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    fig = _figure()
    atomic_savefig(fig, tmp_path / "f.png", dpi=80)
    plt.close(fig)
    assert fig.get_layout_engine() is None
    assert (tmp_path / "f.png").read_bytes() == buf.getvalue()


def test_a_layout_asked_for_in_rcparams_is_left_alone(tmp_path):
    # there set_layout_engine(None) would install an engine instead of removing one: nothing is changed
    with plt.rc_context({"figure.autolayout": True}):
        fig = _figure()
        engine = fig.get_layout_engine()
        atomic_savefig(fig, tmp_path / "f.png", dpi=80)
        assert fig.get_layout_engine() is engine
        plt.close(fig)
