"""``render_mode="rgb_array"`` frames of the design envs: the step response of the last design, as an image.

matplotlib is drawn off-screen on its own ``Figure`` with the Agg canvas (no pyplot, no global backend
switch), so rendering works in worker processes and on machines without a display.
"""

from __future__ import annotations

import numpy as np

from qcar_gym.model.params import DESIGN_NAMES, DESIGN_UNITS

#: Frame size [pixels] (width, height) of :func:`design_frame`.
FRAME_SIZE: tuple[int, int] = (480, 320)
_DPI = 80


def _canvas():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = FRAME_SIZE
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
    return fig, FigureCanvasAgg(fig)


def _pixels(canvas) -> np.ndarray:
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def empty_frame() -> np.ndarray:
    """The frame before any step: the same size, saying that no design has been chosen yet."""
    fig, canvas = _canvas()
    fig.text(0.5, 0.5, "no design yet: step the env", ha="center", va="center", fontsize=12)
    return _pixels(canvas)


def design_figure(problem, x: np.ndarray, value: float | None = None, objective: str = ""):
    """The :func:`design_frame` figure (a matplotlib ``Figure`` on its own Agg canvas, ``figure.canvas``; not
    drawn yet).

    Two panels share the time axis: road ``z_r`` with the body ``z_s`` and thorax ``z_t`` displacements [mm],
    and the head acceleration ``a_t`` [m/s^2]; the title gives the design ``(k_c, c_c, k_s, c_s)`` with units and
    the objective's value.
    """
    resp = problem.response(np.asarray(x, dtype=float)[None, :])
    resp = getattr(resp, "response", resp).single(0)  # the ride problem's WeightedResponse holds the Response
    fig, _ = _canvas()  # the canvas stays reachable as fig.canvas
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = resp.t
    ax1.plot(t, 1e3 * resp.z_r, "k--", lw=1, label="road $z_r$")
    ax1.plot(t, 1e3 * resp.z[2], color="C0", lw=1, label="body $z_s$")
    ax1.plot(t, 1e3 * resp.z_t, color="C3", lw=1, label="thorax $z_t$")
    ax1.set_ylabel("displacement [mm]", fontsize=8)
    ax1.legend(loc="lower right", fontsize=7)
    ax2.plot(t, resp.a_t, color="C3", lw=1)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("head accel. $a_t$ [m/s$^2$]", fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    design = ", ".join(f"{n}={v:.4g} {u}" for n, v, u in zip(DESIGN_NAMES, x, DESIGN_UNITS))
    title = design if value is None else f"{design}\n{objective or 'J'} = {value:.4g}"
    fig.suptitle(title, fontsize=8)
    # fixed margins for the fixed frame size: tight_layout would cost half the frame's time
    fig.subplots_adjust(left=0.14, right=0.975, bottom=0.13, top=0.86, hspace=0.1)
    return fig


def design_frame(problem, x: np.ndarray, value: float | None = None, objective: str = "") -> np.ndarray:
    """RGB image ``(320, 480, 3)`` uint8 of design ``x``'s response on ``problem``'s road: :func:`design_figure`
    drawn."""
    return _pixels(design_figure(problem, x, value, objective).canvas)


__all__ = ["FRAME_SIZE", "design_figure", "design_frame", "empty_frame"]
