"""What a job's output folder records about how it was made: the config (as given and as resolved) and the
environment (package versions, Python, machine, command line, time)."""

from __future__ import annotations

import functools
import json
import os
import pathlib
import platform
import sys
from datetime import UTC, datetime
from importlib import metadata

from qcar_gym.utils.fileio import atomic_write_text

_VERSIONED = ("qcar-gym", "numpy", "scipy", "gymnasium", "stable-baselines3", "cma", "torch", "dask",
              "distributed", "tqdm", "matplotlib")


@functools.cache
def _package_versions() -> tuple[tuple[str, str | None], ...]:
    # read once per process: each metadata lookup scans site-packages
    out = []
    for name in _VERSIONED:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


def environment() -> dict:
    """Package versions, Python and machine description, command line and UTC time."""
    versions = dict(_package_versions())
    return {"time_utc": datetime.now(UTC).isoformat(timespec="seconds"), "argv": sys.argv,
            "python": sys.version, "platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor(), "cpu_count": os.cpu_count(), "packages": versions}


def save_metadata(config_data: dict, out_dir: pathlib.Path, config_text: str | None) -> None:
    """Write ``config.toml`` (the text as given), ``config.json`` (``config_data``, the resolved config) and
    ``environment.json`` into ``out_dir`` (created), each atomically."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if config_text is not None:
        atomic_write_text(out_dir / "config.toml", config_text)
    atomic_write_text(out_dir / "config.json", json.dumps(config_data, indent=1))
    atomic_write_text(out_dir / "environment.json", json.dumps(environment(), indent=1))



__all__ = ["environment", "save_metadata"]
