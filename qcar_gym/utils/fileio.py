"""Atomic file writes (a reader, or a crash, never sees a half-written file) and the package's shipped JSON data."""

from __future__ import annotations

import io
import json
import os
import pathlib
from importlib import resources


def package_data_path(*parts: str) -> pathlib.Path:
    """Path of a file shipped in the package's data folder, ``qcar_gym/data/<parts...>`` (it may not exist)."""
    return pathlib.Path(str(resources.files("qcar_gym").joinpath("data", *parts)))


def read_package_json(name: str) -> dict:
    """The JSON file ``qcar_gym/data/<name>`` shipped with the package; ``{}`` when it is absent."""
    try:
        text = resources.files("qcar_gym").joinpath("data", name).read_text()
    except FileNotFoundError:
        return {}
    return json.loads(text)


def atomic_write_bytes(path: str | pathlib.Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then ``os.replace``. A write that
    fails (a full disk, an interruption) removes its temporary file and leaves ``path`` as it was."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | pathlib.Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode())


def atomic_savefig(fig, path: str | pathlib.Path, **kwargs) -> None:
    """Save a matplotlib figure to ``path`` atomically (format from the suffix).

    The project's figures are made at the resolution they are saved at (``plt.subplots(..., dpi=d)``, saved with
    ``dpi=d``): ``tight_layout`` and saving then share one renderer and its text measurements.
    ``fig.tight_layout()`` leaves a placeholder layout engine on the figure, and ``savefig`` runs a whole extra
    (non-rendering) draw before saving a figure that has any engine; the layout is already done, so the
    placeholder is dropped first (the same bytes, less time: docs/performance.md)."""
    _drop_placeholder_layout(fig)
    path = pathlib.Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **kwargs)
    atomic_write_bytes(path, buf.getvalue())


def _drop_placeholder_layout(fig) -> None:
    import matplotlib
    from matplotlib.layout_engine import PlaceHolderLayoutEngine

    rc = matplotlib.rcParams
    # with either rc setting, set_layout_engine(None) would install a real engine instead of removing it
    if (isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine) and not rc["figure.autolayout"]
            and not rc["figure.constrained_layout.use"]):
        fig.set_layout_engine(None)
