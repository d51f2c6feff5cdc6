"""``qcar`` command-line smoke tests, run in-process through ``main`` (``python -m qcar_gym.cli`` runs as a real
process in tests/test_sweep_faults.py: the SIGTERM and Ctrl-C tests of ``qcar bench``)."""

import json
import pathlib

import numpy as np
import pytest

import qcar_gym
from qcar_gym.utils import exitcodes
from qcar_gym.cli import main


def test_evaluate_json(capsys):
    assert main(["evaluate", "2500", "131.59", "16000", "980", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    expected = qcar_gym.make_problem().evaluate(np.array([2500, 131.59, 16000, 980]))
    for k, v in expected.items():
        assert out["metrics"][k] == pytest.approx(float(v[0]), rel=1e-12)
    assert out["metrics"]["CF"] == pytest.approx(3.26, abs=0.005)


def test_evaluate_outside_box_is_a_clear_error(capsys):
    assert main(["evaluate", "100", "131.59", "16000", "980"]) == 64  # EX_USAGE
    err = capsys.readouterr().err
    assert "k_c=100.0 is outside the design box [2500.0, 20000.0]" in err


def test_reproduce_writes_table_and_figures(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["reproduce", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"table1.md", "table1.csv"} <= names
    assert len([n for n in names if n.endswith(".png")]) == 5
    assert str(out) in capsys.readouterr().out
    table = (out / "table1.md").read_text()
    for row in ("Classic (lower)", "Classic (upper)", "SMA", "HA", "CF", "SD", "TD", "Mixed"):
        assert f"| {row} |" in table
    lines = (out / "table1.csv").read_text().splitlines()
    assert lines[0].split(",")[:7] == ["objective", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]", "CF [-]",
                                      "VDV [m/s^1.75]"]
    mixed = lines[-1].split(",")
    assert float(mixed[-1]) == pytest.approx(qcar_gym.make_problem().reference("mixed").fun, rel=1e-9)


# Negative numbers, --version, help, reference ----------------------------------------------------------------------
@pytest.mark.parametrize("value, needle", [("-1e3", "outside the design box"), ("-1000", "outside the design box"),
                                           ("-.5", "outside the design box"), ("-inf", "finite"),
                                           ("-nan", "finite"), ("-1E+3", "outside the design box")])
def test_evaluate_parses_negative_numbers_and_refuses_them(capsys, value, needle):
    assert main(["evaluate", value, "131.59", "16000", "980"]) == exitcodes.EXIT_USAGE
    err = capsys.readouterr().err
    assert needle in err and "k_c" in err and "required" not in err


def test_evaluate_negative_number_in_any_position_and_with_json(capsys):
    assert main(["evaluate", "--json", "2500", "131.59", "16000", "-1e3"]) == exitcodes.EXIT_USAGE
    assert "c_s" in capsys.readouterr().err
    assert main(["evaluate", "2500", "131.59", "16000", "980", "--json"]) == 0  # options still options


def test_version(capsys):
    from importlib import metadata

    import qcar_gym

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"qcar-gym {qcar_gym.__version__}"
    assert qcar_gym.__version__ == metadata.version("qcar-gym")  # the installed version, not a stale copy
    with pytest.raises(SystemExit) as exc:  # among other options, argparse's action answers the same
        main(["--version", "evaluate"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"qcar-gym {qcar_gym.__version__}"


@pytest.mark.parametrize("argv", [[], ["evaluate"], ["reproduce"], ["reference"], ["bench"], ["report"]])
def test_help_has_no_rest_markup(capsys, argv):
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    text = capsys.readouterr().out
    assert "usage: qcar" in text and "`" not in text and ":func:" not in text


def test_reference_refuses_the_package_cache(capsys, monkeypatch):
    from qcar_gym.problems import store

    def no_solving(*a, **k):
        raise AssertionError("started solving")

    monkeypatch.setattr(store, "write_references", no_solving)
    package = pathlib.Path(qcar_gym.__file__).parent / "data" / store.REFERENCES_FILE
    before = package.read_bytes()
    assert main(["reference"]) == exitcodes.EXIT_USAGE
    assert "--force-package-cache" in capsys.readouterr().err
    assert main(["reference", "--write", str(package)]) == exitcodes.EXIT_USAGE
    assert package.read_bytes() == before
