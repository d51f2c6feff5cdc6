"""``qcar evaluate --problem ride`` and ``qcar ride``: metrics with units, constraint margins, comfort labels."""

import json
import re

import numpy as np
import pytest

import qcar_gym
from qcar_gym.cli import main

X = ["2500", "250.6", "8000", "1340"]


def _shown(text, name):
    """``(value, unit)`` of the line ``name = VALUE UNIT`` of ``qcar evaluate``'s text (values are printed to 8
    significant digits)."""
    found = re.search(rf"^ *{name} = (\S+) (\S+)$", text, flags=re.MULTILINE)
    assert found is not None, (name, text)
    return float(found.group(1)), found.group(2)


def test_evaluate_ride_json_matches_the_problem(capsys):
    assert main(["evaluate", "--problem", "ride", "--road-class", "D", "--speed", "20", "--s-max", "0.05", *X,
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    prob = qcar_gym.make_problem("ride", road_class="D", speed=20.0, s_max=0.05)
    x = np.array([float(v) for v in X])
    for k, v in prob.evaluate(x).items():
        assert out["metrics"][k] == pytest.approx(float(v[0]), rel=1e-12)
        assert out["units"][k] in ("m/s^2", "m", "1")
    g = prob.constraints(x)
    assert out["constraints"] == pytest.approx({k: float(v[0]) for k, v in g.items()}, rel=1e-12)
    assert out["feasible"] == all(float(v[0]) <= 0 for v in g.values())
    assert out["comfort"] == list(qcar_gym.metrics.iso2631.comfort_labels(out["metrics"]["AW_seat"]))
    assert out["config"] == {"road_class": "D", "speed": 20.0, "s_max": 0.05}  # was "scenario"


def test_evaluate_ride_text_has_units_margins_and_label(capsys):
    assert main(["evaluate", "--problem", "ride", *X]) == 0
    text = capsys.readouterr().out
    value, unit = _shown(text, "AW_seat")
    assert value == pytest.approx(0.280172, abs=5e-7) and unit == "m/s^2"
    value, unit = _shown(text, "SD_rms")
    assert value == pytest.approx(0.0116666, abs=5e-8) and unit == "m"
    assert "rattle = " in text and "(3 SD_rms - s_max <= 0: ok)" in text
    assert "feasible = yes" in text and "comfort = not uncomfortable" in text
    # an infeasible design says so
    assert main(["evaluate", "--problem", "ride", "20000", "1649.3", "24000", "490"]) == 0
    text = capsys.readouterr().out
    assert "VIOLATED" in text and "feasible = no" in text


def test_evaluate_paper_has_units(capsys):
    assert main(["evaluate", "2500", "131.59", "16000", "980"]) == 0
    text = capsys.readouterr().out
    assert "HA = 0.1542798" in text and "m²/s³" in text and "k_c = 2500 N/m" in text
    assert main(["evaluate", "2500", "131.59", "16000", "980", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["units"]["VDV"] == "m/s^1.75"


@pytest.mark.parametrize("argv, msg", [
    (["evaluate", "--speed", "20", *X], "unknown parameter(s) ['speed']"),  # the paper problem has no speed
    (["evaluate", "--problem", "ride", "--road-class", "Z", *X], "road_class must be one of"),
    (["evaluate", "--problem", "ride", "--speed", "-1", *X], "speed must be a finite number > 0"),
    (["evaluate", "--problem", "ride", "100", "250.6", "8000", "1340"], "outside the design box"),
])
def test_evaluate_ride_bad_input(argv, msg, capsys):
    assert main(argv) == 64
    assert msg in capsys.readouterr().err


def test_qcar_ride_writes_the_figures(tmp_path, capsys):
    assert main(["ride", "--out", str(tmp_path), "--seed", "3"]) == 0
    out = capsys.readouterr().out
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ride_comfort_vs_rattle.png", "ride_head_time.png", "ride_seat_psd.png"]
    assert all((tmp_path / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)
    best = qcar_gym.make_problem("ride").reference("AW_seat")
    assert f"constrained AW_seat optimum: {best.fun:.6g} m/s^2 (not uncomfortable)" in out
