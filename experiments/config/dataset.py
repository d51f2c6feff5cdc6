"""The ``[dataset]`` table of ``qcar dataset --config FILE``: a dataset of optimal designs at many conditions."""

from __future__ import annotations

import dataclasses
import pathlib
from dataclasses import dataclass

from experiments.config.common import NO_ENTRIES, Table, check_keys, mapping, thaw

_DATASET_KEYS = ("problem", "objective", "sampling", "n", "seed", "levels", "out", "problem_kwargs")


@dataclass(frozen=True)
class DatasetConfig:
    """The ``[dataset]`` table of a TOML file read by ``qcar dataset --config FILE``::

        [dataset]
        problem = "ride"          # a problem with conditions (qcar_gym.condition_space)
        # objective = "AW_seat"   # default: the problem's default ("mixed" / "AW_seat")
        sampling = "uniform"      # or "grid"
        n = 256                   # uniform: number of conditions
        seed = 0                  # uniform: numpy.random.default_rng(seed)
        # levels = { m = 5, speed = 6 }   grid: values per continuous condition (default 5)
        out = "results/dataset"
        # [dataset.problem_kwargs]        the problem's other keywords, e.g. s_max = 0.05

    Unknown keys and bad values raise ``ValueError`` naming them.
    """

    problem: str = "ride"
    objective: str | None = None
    sampling: str = "uniform"
    n: int = 256
    seed: int = 0
    levels: Table = NO_ENTRIES
    out: str = "results/dataset"
    problem_kwargs: Table = NO_ENTRIES

    def __post_init__(self) -> None:
        from qcar_gym.problems.registry import condition_space

        if not isinstance(self.problem, str):
            raise ValueError(f"dataset.problem must be a problem name string, got {self.problem!r}")
        condition_space(self.problem)  # a problem with conditions
        if self.objective is not None and not isinstance(self.objective, str):
            raise ValueError(f"dataset.objective must be a string, got {self.objective!r}")
        if not isinstance(self.out, str) or not self.out:
            raise ValueError(f"dataset.out must be a non-empty path string, got {self.out!r}")
        if self.levels and self.sampling != "grid":
            raise ValueError(f"dataset.levels {dict(thaw(self.levels))} apply to sampling = 'grid', not to "
                             f"sampling = {self.sampling!r}")
        sampling = self.sampling_spec()  # validates sampling, n, seed, levels
        sampling.conditions(condition_space(self.problem))  # levels against the problem's conditions

    def sampling_spec(self):
        """The :class:`qcar_gym.problems.datasets.Sampling` of this config."""
        from qcar_gym.problems.datasets import Sampling

        return Sampling(method=self.sampling, n=self.n, seed=self.seed, levels=tuple(thaw(self.levels) and
                                                                                    sorted(thaw(self.levels).items())))

    def replace(self, **changes) -> "DatasetConfig":
        """A validated copy with some fields replaced (``None`` values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


def dataset_config_from_dict(data: dict) -> DatasetConfig:
    """Validate a parsed TOML document holding a ``[dataset]`` table."""
    check_keys("the dataset config", data, ("dataset",))
    table = data.get("dataset", {})
    check_keys("[dataset]", table, _DATASET_KEYS)
    kw = {k: v for k, v in table.items() if k not in ("levels", "problem_kwargs")}
    cfg = DatasetConfig(**kw, levels=mapping("dataset.levels", table.get("levels", {})),
                        problem_kwargs=mapping("dataset.problem_kwargs", table.get("problem_kwargs", {})))
    return cfg


def load_dataset_config(path: str | pathlib.Path) -> DatasetConfig:
    """Read and validate the ``[dataset]`` table of a TOML file."""
    from experiments.config.common import read_toml

    return dataset_config_from_dict(read_toml(path)[1])


__all__ = ["DatasetConfig", "dataset_config_from_dict", "load_dataset_config"]
