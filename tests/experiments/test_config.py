"""The configs of every track, checked when they load: unknown keys, bad types and values, labels that are no file
names, optimiser and method options, objectives, missing extras -- each refused naming the field."""

from __future__ import annotations

import json
import tomllib

import pytest

from experiments import config as cfg
from experiments.config.amortised import parse_amortised
from experiments.config.mo import mo_config_from_dict
from qcar_gym.cli import main as qcar_main
from qcar_gym.utils import exitcodes
from qcar_gym.utils.extras import MissingExtraError

_P = {"objective": "HA"}
_O = [{"name": "random"}]


def test_default_config_covers_the_papers_comparison():
    config, text = cfg.load_config(None)
    paper = [p for p in config.problems if p.problem == "paper"]
    assert {p.objective for p in paper} == {"mixed", "HA", "CF", "SD", "TD"}
    assert all(p.make().road.name == "step" for p in paper)
    # and one constrained ride problem: AW_seat, class C, 25 m/s
    (ride,) = [p for p in config.problems if p.problem != "paper"]
    sc = ride.make().scenario
    assert (ride.problem, ride.objective, sc.road_class, sc.speed, sc.s_max) == ("ride", "AW_seat", "C", 25.0, 0.035)
    assert {o.method for o in config.optimizers} == {"ga", "cmaes", "de", "rl", "random"}
    assert config.seeds == 15
    assert tomllib.loads(text)["experiment"]["budget"] == config.budget


@pytest.mark.parametrize("text, needle", [
    ("[experiment]\nbudgett = 3\n", "budgett"),
    ("[experiment]\n[[problems]]\nobjective = 'mixed'\ncolour = 1\n", "colour"),
    ("[[problems]]\nobjective = 'mixed'\n[[optimizers]]\nname = 'random'\nflavour = 2\n", "flavour"),
    ("[extra]\n", "extra"),
])
def test_unknown_keys_are_named(text, needle):
    with pytest.raises(ValueError, match=needle):
        cfg.config_from_dict(tomllib.loads(text))


@pytest.mark.parametrize("data, needle", [
    ({"experiment": {"budget": 0}}, "budget"),
    ({"experiment": {"seeds": 2.5}}, "seeds"),
    ({"experiment": {"master_seed": -1}}, "master_seed"),
    ({"problems": [{"objective": "comfort"}]}, "comfort"),
    ({"problems": [{"objective": "HA", "road": "cobbles"}]}, "cobbles"),
    ({"problems": [{"objective": "HA", "overrides": {"mass": 3}}]}, "mass"),
    ({"problems": [{"objective": "HA"}, {"objective": "HA"}], "optimizers": [{"name": "random"}]}, "duplicates"),
    ({"problems": [{"objective": "HA"}], "optimizers": [{"name": "simplex"}]}, "simplex"),
    ({"problems": [{"objective": "HA"}], "optimizers": [{"name": "a/b", "method": "random"}]}, "a/b"),
    ({"problems": [{"problem": "nowhere", "objective": "HA"}]}, "nowhere"),
    ({"problems": [{"problem": "ride", "objective": "AW_seat", "road_class": "Z"}]}, "road_class"),
    ({"problems": [{"problem": "ride", "objective": "AW_seat", "speed": -1}]}, "speed"),
    ({"problems": [{"problem": "robust", "objective": "AW_seat", "base": "robust"}]}, "base"),
    ({"problems": [{"problem": "robust", "objective": "AW_seat", "distribution": {"kind": "cauchy"}}]}, "cauchy"),
])
def test_bad_values_raise_with_field_and_value(data, needle):
    with pytest.raises(ValueError, match=needle):
        cfg.config_from_dict(data)


def test_config_round_trips_through_plain_data():
    data = {"experiment": {"budget": 30, "seeds": 3},
            "problems": [{"objective": "J_mixed"},
                         {"objective": "HA", "road": "bump", "road_kwargs": {"height": 0.03},
                          "overrides": {"m": 80.0, "bounds": [[2500, 20000], [131.59, 1649.3], [8000, 24000],
                                                              [490, 1470]]}},
                         {"problem": "ride", "objective": "SD_rms", "road_class": "B"},
                         {"problem": "robust", "objective": "AW_seat", "statistic": "worst",
                          "distribution": {"kind": "normal", "mean": 80.0, "sd": 5.0}}],
            "optimizers": [{"name": "de-rand", "method": "de", "options": {"strategy": "rand1bin"}}]}
    c = cfg.config_from_dict(data)
    # labels default to the canonical objective; the robust one's is explicit (its statistic is in the name)
    assert [p.name for p in c.problems] == ["mixed", "HA", "SD_rms", "AW_seat_worst"]
    assert c.problems[1].make().params.m == 80.0 and c.problems[1].make().road.name == "bump"
    assert c.problems[3].make().distribution.sd == 5.0
    assert c.optimizers[0].kwargs == {"strategy": "rand1bin"}
    assert cfg.config_from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_overrides_narrow_and_extend():
    config, _ = cfg.load_config(None)
    c = cfg.with_overrides(config, optimizers=["random", "de"], objectives=["HA", "SMA", "DTL"], seeds=3, budget=40)
    assert [o.name for o in c.optimizers] == ["random", "de"]
    # SMA has no problem in the config: the first registered problem with that objective (the paper's); DTL a ride one
    assert [(p.problem, p.objective) for p in c.problems] == [("paper", "HA"), ("paper", "SMA"), ("ride", "DTL")]
    assert (c.seeds, c.budget, c.amortised) == (3, 40, ())
    with pytest.raises(ValueError, match="nelder"):
        cfg.with_overrides(config, optimizers=["nelder"])
    with pytest.raises(ValueError, match="speed"):
        cfg.with_overrides(config, objectives=["speed"])


# Values of the wrong type: each problem's own checks, named under the table ----------------------------------------
@pytest.mark.parametrize("problem, needle", [
    ({"objective": ["mixed"]}, r"problems\[0\]\.objective"),
    ({**_P, "overrides": {"bounds": {"a": 1}}}, r"problems\[0\]: bounds"),
    ({**_P, "overrides": {"bounds": [["2500", "20000"]] * 4}}, r"problems\[0\]: bounds.*'2500'"),
    ({**_P, "overrides": {"bounds": [[True, 20000]] * 4}}, r"problems\[0\]: bounds.*True"),
    ({**_P, "overrides": {"m": "80"}}, r"problems\[0\]: m must be"),
    ({**_P, "road": "iso8608", "road_kwargs": {"n_waves": 400.0}}, r"problems\[0\]: n_waves"),
    ({**_P, "road": "iso8608", "road_kwargs": {"n_waves": float("inf")}}, r"problems\[0\]: n_waves"),
    ({**_P, "road": "iso8608", "road_kwargs": {"seed": True}}, r"problems\[0\]: seed"),
])
def test_config_values_of_the_wrong_type_name_the_field(problem, needle):
    with pytest.raises(ValueError, match=needle):
        cfg.config_from_dict({"problems": [problem], "optimizers": _O})


def test_well_typed_values_still_load():
    box = [[2500, 20000], [131.59, 1649.3], [8000, 24000], [490, 1470]]  # ints and floats both fine
    c = cfg.config_from_dict({"problems": [{**_P, "road": "iso8608", "road_kwargs": {"n_waves": 40, "speed": 20}},
                                           {**_P, "name": "HA-80", "overrides": {"m": 80, "bounds": box}}],
                              "optimizers": [{"name": "de", "options": {"mutation": [0.5, 1.0]}}]})
    assert c.problems[0].make().road.n_waves == 40 and c.problems[1].make().params.m == 80.0


@pytest.mark.parametrize("label", ["random\n", "random\nx", "\nrandom", "../up", "/abs", ".hidden", "a b"])
def test_labels_that_are_no_file_names_are_refused(label):
    with pytest.raises(ValueError, match="optimizers\\[0\\].name"):
        cfg.config_from_dict({"problems": [_P], "optimizers": [{"name": label, "method": "random"}]})


@pytest.mark.parametrize("options, needle", [({"popsiz": 3}, "popsiz"), ({"popsize": 0}, "popsize=0")])
def test_optimiser_options_are_checked_when_the_config_loads(options, needle):
    with pytest.raises(ValueError, match=f"optimizers\\[0\\] .*'de'.*{needle}"):
        cfg.config_from_dict({"problems": [_P], "optimizers": [{"name": "de", "options": options}]})


@pytest.mark.parametrize("toml", ['objective = ["mixed"]', 'objective = "HA"\n[problems.overrides]\nbounds = {a = 1}',
                                  'objective = "HA"\nroad = "iso8608"\n[problems.road_kwargs]\nn_waves = 400.0',
                                  'objective = "HA"\nroad = "iso8608"\n[problems.road_kwargs]\nn_waves = inf',
                                  'problem = "ride"\nobjective = "AW_seat"\nroad_class = "Z"'])
def test_bad_config_values_exit_64_not_a_traceback(tmp_path, capsys, toml):
    path = tmp_path / "cfg.toml"
    path.write_text(f'[[problems]]\n{toml}\n[[optimizers]]\nname = "random"\n')
    assert qcar_main(["bench", "--config", str(path), "--out", str(tmp_path / "o")]) == exitcodes.EXIT_USAGE
    err = capsys.readouterr().err
    assert "problems[0]" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # refused before anything is written


# The MO and amortised tracks: the same checks at load --------------------------------------------------------------
_MO = {"experiment": {"track": "mo"}, "fronts": [{"pair": ["HA", "SD"]}], "methods": [{"name": "random"}]}


@pytest.mark.parametrize("change, needle", [
    ({"fronts": [{"pair": ["HA", "SD"], "name": "../../x"}]}, r"fronts\[0\]\.name"),
    ({"fronts": [{"pair": ["HA", "SD"], "name": "/tmp/abs"}]}, r"fronts\[0\]\.name"),
    ({"fronts": [{"pair": ["HA", "SD"], "name": "a\nb"}]}, r"fronts\[0\]\.name"),
    ({"methods": [{"name": "x/y", "method": "random"}]}, r"methods\[0\]\.name"),
    ({"methods": [{"name": "nsga2", "options": {"pop_size": -3}}]}, "pop_size=-3"),
    ({"methods": [{"name": "nsga2", "options": {"popsize": 3}}]}, "popsize"),
    ({"methods": [{"name": "nsga3"}]}, "nsga3"),
    ({"fronts": [{"pair": ["HA", "XX"]}]}, "XX"),
    ({"fronts": [{"problem": "ride", "pair": ["AW_seat", "SD_rms"], "problem_kwargs": {"road_class": "F"}}]},
     r"fronts\[0\].*no feasible design"),
])
def test_mo_configs_are_checked_when_they_load(change, needle):
    with pytest.raises(ValueError, match=needle):
        mo_config_from_dict({**_MO, **change})


def test_mo_pairs_are_stored_canonical():
    c = mo_config_from_dict({**_MO, "fronts": [{"pair": ["J_mixed", "SD"]}]})
    assert c.fronts[0].pair == ("mixed", "SD") and c.fronts[0].name == "paper-mixed-SD"


_AM = {"name": "t", "problem": "ride", "test_size": 2, "budget": 20, "methods": ["random"], "dataset_sizes": [1]}


@pytest.mark.parametrize("change, needle", [
    ({"name": "../x"}, "amortised.name"),
    ({"objective": "XX"}, "XX"),
    ({"methods": ["rl"], "options": {"rl": {"learning_rate": -1}}}, "learning_rate"),
    ({"methods": ["rl"], "options": {"rl": {"n_envs": 0}}}, "n_envs"),
    ({"methods": ["rl"], "options": {"rl": {"net_arch": [64, "x"]}}}, "net_arch"),
    ({"methods": ["rl"], "options": {"rl": {"gamma": 0.9}}}, "gamma"),
    ({"methods": ["de"], "options": {"de": {"popsize": 0}}}, "popsize"),
    ({"methods": ["simplex"]}, "simplex"),
    ({"ranges": {"road_class": ["F"]}}, "road_class"),
])
def test_amortised_tables_are_checked_when_they_load(change, needle):
    with pytest.raises(ValueError, match=needle):
        parse_amortised(0, {**_AM, **change})


# Missing extras: refused at load, exit 64, naming the extra --------------------------------------------------------
def _missing(monkeypatch, *modules):
    from experiments.config import extras

    monkeypatch.setattr(extras, "available", lambda m: m.split(".")[0] not in modules)


@pytest.mark.parametrize("args, missing, extra", [
    (["--optimizers", "rl", "--objectives", "HA"], ("torch", "stable_baselines3"), "rl"),
    (["--optimizers", "random", "--objectives", "HA", "--scheduler", "tcp://127.0.0.1:1"], ("distributed",), "dask"),
])
def test_a_missing_extra_is_named_before_any_run(tmp_path, capsys, monkeypatch, args, missing, extra):
    _missing(monkeypatch, *missing)
    out = tmp_path / "o"
    assert qcar_main(["bench", *args, "--seeds", "1", "--budget", "5", "--out", str(out), "--no-progress"]) == 64
    err = capsys.readouterr().err
    assert f'qcar-gym[{extra}]' in err and "Traceback" not in err
    assert not out.exists()


def test_the_mo_track_names_its_extra_before_any_run(tmp_path, capsys, monkeypatch):
    _missing(monkeypatch, "moocore")
    path = tmp_path / "mo.toml"
    path.write_text(f'[experiment]\ntrack = "mo"\nout = "{(tmp_path / "o").as_posix()}"\n[[fronts]]\npair = ["HA", "SD"]'
                    '\n[[methods]]\nname = "random"\n')
    assert qcar_main(["bench", "--config", str(path), "--no-progress"]) == 64
    err = capsys.readouterr().err
    assert "moocore" in err and "qcar-gym[mo]" in err and not (tmp_path / "o").exists()


def test_one_missing_extra_error_everywhere():
    """The package's one class for a missing extra: the peers', the SB3 adapter's and the configs' are the same."""
    import optimizers.peers
    from qcar_gym.utils import extras

    assert optimizers.peers.MissingExtraError is MissingExtraError is extras.MissingExtraError
    assert issubclass(MissingExtraError, ImportError)
    msg = extras.missing_extra_message("nevergrad", "the nevergrad peer optimisers")
    assert msg.startswith("the optional package 'nevergrad', needed for the nevergrad peer optimisers, is not")
    assert 'pip install "qcar-gym[peers]"' in msg


def test_a_problem_without_any_feasible_design_is_refused_before_any_run(tmp_path, capsys):
    """An ISO 8608 class F road at 25 m/s: no design of the box meets the rattle-space constraint, so there is no
    reference to score a run against: exit 64 before the first run (not a failing report afterwards)."""
    path = tmp_path / "cfg.toml"
    out = tmp_path / "o"
    path.write_text(f'[experiment]\nout = "{out.as_posix()}"\nbudget = 5\nseeds = 1\n[[problems]]\nproblem = "ride"\n'
                    'objective = "AW_seat"\nroad_class = "F"\n[[optimizers]]\nname = "random"\n')
    assert qcar_main(["bench", "--config", str(path), "--no-progress", "--jobs", "1"]) == exitcodes.EXIT_USAGE
    err = capsys.readouterr().err
    assert "no feasible design" in err and "AW_seat" in err
    assert not (out / "runs").exists()
