"""Declarative configs of every track, one module per family: the single-objective sweep (:mod:`.single`, with its
``[[amortised]]`` tables, :mod:`.amortised`), the multi-objective track (:mod:`.mo`), the RL control track
(:mod:`.control`), the dataset build (:mod:`.dataset`); what they share (:mod:`.common`) and the extras check
(:mod:`.extras`)."""

from __future__ import annotations

import pathlib

from experiments.config.amortised import AmortisedSpec
from experiments.config.common import Table, read_toml, thaw
from experiments.config.control import AgentSpec, ControlConfig, TaskSpec, control_config_from_dict, is_control_config
from experiments.config.dataset import DatasetConfig, dataset_config_from_dict, load_dataset_config
from experiments.config.extras import check_extras
from experiments.config.mo import FrontSpec, MethodSpec, MOConfig, is_mo_config, mo_config_from_dict
from experiments.config.single import (ExperimentConfig, OptimizerSpec, ProblemSpec, config_from_dict,
                                           load_config, read_saved_config, with_overrides)


def load_any(path: str | pathlib.Path | None):
    """``(config, text)`` of a bench config file of any track (``None``: the packaged default): an
    :class:`MOConfig` when ``[experiment] track = "mo"``, a :class:`ControlConfig` when ``track = "control"``,
    else an :class:`ExperimentConfig`."""
    if path is None:
        return load_config(None)
    text, data = read_toml(path)
    if is_mo_config(data):
        return mo_config_from_dict(data), text
    if is_control_config(data):
        return control_config_from_dict(data), text
    return config_from_dict(data), text


def read_saved(out_dir: str | pathlib.Path):
    """The resolved config saved in a bench output folder (``config.json``), of any track."""
    import json

    p = pathlib.Path(out_dir) / "config.json"
    if p.is_file():
        try:
            data = json.loads(p.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{p} cannot be read as JSON: {exc}") from None
        if is_mo_config(data) or is_control_config(data):
            try:
                return (mo_config_from_dict(data) if is_mo_config(data)
                        else control_config_from_dict(data, check_agents=False))
            except ValueError as exc:
                raise ValueError(f"{p}: {exc}") from None
    return read_saved_config(out_dir)


__all__ = ["AgentSpec", "AmortisedSpec", "ControlConfig", "DatasetConfig", "ExperimentConfig", "FrontSpec",
           "MOConfig", "MethodSpec", "OptimizerSpec", "ProblemSpec", "Table", "TaskSpec", "check_extras",
           "config_from_dict", "control_config_from_dict", "dataset_config_from_dict", "is_control_config", "is_mo_config", "load_any",
           "load_config", "load_dataset_config", "mo_config_from_dict", "read_saved", "read_saved_config",
           "read_toml", "thaw", "with_overrides"]
