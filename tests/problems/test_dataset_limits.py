"""Dataset sizes a typo gives are refused before anything is allocated or solved."""

from __future__ import annotations

import pytest

from qcar_gym.problems.datasets import MAX_ROWS, Sampling
from qcar_gym.cli import main as qcar_main


def test_a_uniform_sample_beyond_the_limit_is_refused():
    Sampling(method="uniform", n=MAX_ROWS)
    with pytest.raises(ValueError, match=r"sampling n=1000000000000: at most 1_000_000 conditions"):
        Sampling(method="uniform", n=10**12)


def test_a_grid_beyond_the_limit_is_refused():
    with pytest.raises(ValueError, match=r"a grid of 2_000_000 conditions; at most 1_000_000"):
        Sampling(method="grid", levels={"m": 2000, "speed": 1000})


def test_the_command_exits_64_naming_the_limit(tmp_path, capsys):
    assert qcar_main(["dataset", "--n", str(10**12), "--out", str(tmp_path / "d"), "--no-progress"]) == 64
    assert "at most 1_000_000 conditions" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
