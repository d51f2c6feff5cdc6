"""Fixtures shared by several test files (each builds something that costs constrained solves)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def small_ride_dataset(tmp_path_factory):
    """A 3-row ride dataset (seeded uniform conditions), built once per test session: ~3 constrained solves.
    Tests that change its files must work on a copy (``shutil.copytree``)."""
    from qcar_gym.problems.datasets import Sampling

    from experiments.tracks.dataset import build_dataset

    return build_dataset("ride", tmp_path_factory.mktemp("ride_dataset") / "d",
                         sampling=Sampling("uniform", n=3, seed=5), progress=False)
