"""The RL control track of `qcar bench`: config checks, seeds, the held-out roads, the references, resume, failures,
the report.

The independent checks run agents of :mod:`tests.support.control_agents` through the track exactly as PPO runs:
one that plays the LQR law must close the passive -> LQR gap (Monte Carlo on the held-out roads against the exact
covariance recursion: 1 within 3 standard errors), one that plays the passive car must close none of it and score
the passive car's exact return ``-T tr(Q P0)`` (the stationary start's expected cost, written here) within 3
standard errors.
"""

from __future__ import annotations

import csv
import json
import tomllib

import numpy as np
import pytest

from experiments.config.control import control_config_from_dict
from experiments.infra.seeds import run_seed
from experiments.tracks.control import (SB3_SEED_RANGE, ControlTrack, evaluate, evaluation_seed, plan_control_runs,
                                        read_control_trace, references)
from qcar_gym.cli import main
from qcar_gym.utils import exitcodes

pytest.importorskip("stable_baselines3")

AGENTS = "tests.support.control_agents"
T, EPISODES, STEPS = 300, 128, 400
CONFIG = f"""
[experiment]
track = "control"
steps = {STEPS}
seeds = 2
master_seed = 11
out = "{{out}}"
eval_episodes = {EPISODES}
checkpoints = 2

[[tasks]]
name = "susp"
actuator = "suspension"
T = {T}

[[agents]]
name = "lqr"
algorithm = "{AGENTS}:LQRAgent"

[[agents]]
name = "passive"
algorithm = "{AGENTS}:PassiveAgent"

[[agents]]
name = "broken"
algorithm = "{AGENTS}:FailingAgent"

[[agents]]
name = "ppo"
n_envs = 2
[agents.options]
n_steps = 50
batch_size = 50
n_epochs = 2
policy_kwargs = {{ net_arch = [8, 8], activation_fn = "Tanh" }}
"""


def _config(out: str) -> str:
    """CONFIG writing into ``out``."""
    return CONFIG.replace("{out}", out)


def _rows(out) -> dict[tuple[str, int], dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {(r["agent"], int(r["seed_index"])): r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """CONFIG run once in-process (--jobs 1): its folder, config file and exit status."""
    tmp = tmp_path_factory.mktemp("control")
    out, cfg = tmp / "control", tmp / "control.toml"
    cfg.write_text(_config(out.as_posix()))
    status = main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress"])
    return out, cfg, status


def _setup():
    from qcar_gym.control.setup import ControlSetup

    return ControlSetup(actuator="suspension", T=T)


def test_the_lqr_agent_closes_the_gap_and_the_passive_one_none_of_it(sweep):
    out, _, status = sweep
    assert status == 2  # the two runs of the failing agent
    rows = _rows(out)
    setup = _setup()
    plant = setup.nominal_plant
    passive_exact = -T * float(np.sum(plant.Q[0] * plant.P0[0]))  # stationary start: every step costs tr(Q P0)
    ref = references(setup)
    assert ref.passive == pytest.approx(passive_exact, rel=1e-9)  # the covariance recursion agrees
    for k in range(2):
        lqr, passive = rows[("lqr", k)], rows[("passive", k)]
        gap, se = float(lqr["gap_closed"]), float(lqr["gap_se"])
        assert 0 < se < 0.1 and abs(gap - 1.0) < 3 * se, (gap, se)
        assert abs(float(lqr["return_mean"]) - ref.controlled) < 3 * float(lqr["return_se"])
        assert lqr["reference"] == "LQR" and int(lqr["steps"]) == STEPS
        # the passive agent on the same roads as the passive car of the run: its paired gap is exactly 0
        assert float(passive["gap_closed"]) == 0.0 and float(passive["gap_se"]) == 0.0
        assert abs(float(passive["return_mean"]) - passive_exact) < 3 * float(passive["return_se"])
        assert float(passive["saturation"]) == 0.0
        # the margins against the passive car's stationary ones (the design is the AW_seat optimum: rattle active)
        sd, dtl = (float(np.sqrt(c @ plant.P0[0] @ c)) for c in plant.outputs[0, 1:])
        assert float(passive["rattle"]) == pytest.approx(3 * sd - setup.s_max, abs=0.1 * setup.s_max)
        assert float(passive["road_holding"]) == pytest.approx(dtl - 1 / 3, abs=0.1 / 3)


def test_every_agent_and_baseline_drives_the_same_held_out_roads(sweep):
    """The report's passive baseline on the held-out roads is the passive agent's return, to the digit; the roads'
    seed is one no training env can have."""
    from qcar_gym.control.policies import PassivePolicy
    from qcar_gym.envs.control import SeatSuspensionControlVectorEnv

    out, _, _ = sweep
    rows = _rows(out)
    config = control_config_from_dict(json.loads((out / "config.json").read_text()), check_agents=False)
    seed = evaluation_seed(config.master_seed)
    ev = evaluate(PassivePolicy(_setup()), SeatSuspensionControlVectorEnv(EPISODES, T=T), seed)
    assert float(rows[("passive", 0)]["return_mean"]) == ev.mean == float(rows[("passive", 1)]["return_mean"])
    (line,) = [x for x in (out / "report.md").read_text().splitlines() if x.startswith("| passive (baseline) |")]
    assert f" | {ev.mean:.2f} ± {ev.se:.2f} | 0.000 ± 0.000 |" in line
    assert seed >= SB3_SEED_RANGE
    for run in plan_control_runs(config):
        assert run.eval_seed == seed and run.seed == run_seed(11, run.task.name, run.agent.name, run.seed_index)
        assert run.seed % SB3_SEED_RANGE < SB3_SEED_RANGE <= seed  # SB3 and the training env get seed % 2**32


def test_a_real_agent_runs_and_its_learning_curve_is_saved(sweep):
    out, _, _ = sweep
    rows = _rows(out)
    for k in range(2):
        assert rows[("ppo", k)]["error"] == "" and int(rows[("ppo", k)]["steps"]) == STEPS
        tr = read_control_trace(out / "runs" / "susp" / "ppo" / f"seed-{k:03d}.npz")
        assert tr["steps"].tolist() == [STEPS // 2, STEPS] and np.isfinite(tr["return_mean"]).all()
        assert tr["return_mean"][-1] == pytest.approx(float(rows[("ppo", k)]["return_mean"]))
    # two seeds, two trainings: different policies
    assert rows[("ppo", 0)]["return_mean"] != rows[("ppo", 1)]["return_mean"]
    assert (out / "susp.png").stat().st_size > 10_000


def test_a_failing_agent_is_recorded_and_the_sweep_goes_on(sweep):
    out, _, _ = sweep
    rows = _rows(out)
    assert [rows[("broken", k)]["error"] for k in range(2)] == ["RuntimeError: this agent fails on purpose"] * 2
    rec = json.loads((out / "runs" / "susp" / "broken" / "seed-000.json").read_text())
    assert "fails on purpose" in rec["traceback"] and not (out / "runs" / "susp" / "broken" / "seed-000.npz").exists()
    report = (out / "report.md").read_text()
    assert "| broken | 0 (2 failed) |" in report and "susp/broken/seed-000: RuntimeError" in report
    assert sum(1 for r in rows.values() if not r["error"]) == 6


def test_resume_skips_finished_runs_and_reruns_what_changed(sweep, tmp_path, capsys):
    import shutil

    out, cfg = tmp_path / "control", tmp_path / "control.toml"
    shutil.copytree(sweep[0], out)  # the other tests read the sweep's folder as it was
    cfg.write_text(_config(out.as_posix()))
    stamp = (out / "runs/susp/lqr/seed-000.json").stat().st_mtime_ns
    capsys.readouterr()
    args = ["bench", "--config", str(cfg), "--jobs", "1", "--no-progress", "--no-figures"]
    assert main([*args, "--optimizers", "lqr,passive"]) == 0
    assert "4 runs (4 already finished, 0 run now)" in capsys.readouterr().out
    assert (out / "runs/susp/lqr/seed-000.json").stat().st_mtime_ns == stamp
    assert main([*args, "--optimizers", "lqr", "--seeds", "3"]) == 0  # one more seed: only it runs
    assert "3 runs (2 already finished, 1 run now)" in capsys.readouterr().out
    assert main([*args, "--optimizers", "lqr", "--seeds", "1", "--budget", "200"]) == 0  # another budget: rerun
    assert "1 runs (0 already finished, 1 run now)" in capsys.readouterr().out
    assert main(["report", str(out), "--no-figures"]) == 0


def test_an_agent_that_misses_its_checkpoints_fails_naming_why(tmp_path):
    data = tomllib.loads(_config((tmp_path / "o").as_posix()))
    data["experiment"]["seeds"] = 1
    data["agents"] = [{"name": "over", "algorithm": f"{AGENTS}:OvershootingAgent"}]
    data["tasks"][0]["T"] = 20
    from experiments.infra.sweep import run_track

    config = control_config_from_dict(data)
    res = run_track(ControlTrack(config), config.out, config_data=config.to_dict(), progress=False)
    assert res.n_failed == 1
    error = _rows(tmp_path / "o")[("over", 0)]["error"]
    assert "took 201 env-steps by checkpoint 1, which is at 200" in error


def test_the_references_are_the_librarys_exact_returns():
    """Sensors: the LQG law's return is the LQG baseline's exact return; semi-active: the references are of an
    unconstrained active force (bounds) on the same passive car."""
    from qcar_gym.control.evaluate import exact_return
    from qcar_gym.control.policies import LQGPolicy, PassivePolicy, lqr_policy
    from qcar_gym.control.setup import ControlSetup

    s = ControlSetup(observation="sensors", T=300)
    ref = references(s)
    assert ref.controller == "LQG" and ref.controlled == pytest.approx(exact_return(LQGPolicy(s)), rel=1e-12)
    assert ref.passive == pytest.approx(exact_return(PassivePolicy(s)), rel=1e-12)
    s = ControlSetup(T=300)
    ref = references(s)
    assert ref.controlled == pytest.approx(exact_return(lqr_policy(s)), rel=1e-12)
    assert ref.passive < ref.controlled < ref.optimum  # the optimum of the episode beats the stationary law
    assert ref.stationary_T != pytest.approx(ref.controlled, rel=1e-3)  # T x the DARE rate is not the episode's
    semi = references(ControlSetup(actuator="semi-active", T=300))
    assert semi.bound and not ref.bound and semi.passive == pytest.approx(ref.passive, rel=1e-9)


def test_the_best_constant_damper_is_what_a_constant_action_scores():
    """The report's semi-active reference: the constant damping's exact return (a linear law of the plant) against
    the Monte Carlo of the env held at that damping, paired with the passive car on the same roads."""
    from qcar_gym.control.policies import PassivePolicy
    from qcar_gym.control.setup import ControlSetup
    from qcar_gym.envs.control import SeatSuspensionControlVectorEnv

    from experiments.report.control import best_constant_damper
    from experiments.tracks.control import gap_closed

    setup = ControlSetup(actuator="semi-active", T=T)
    ref = references(setup)
    c, value = best_constant_damper(setup)
    assert setup.c_min < c < setup.c_max and value > ref.passive
    envs = SeatSuspensionControlVectorEnv(EPISODES, actuator="semi-active", T=T)
    action = float(setup.damping_to_action(c))
    held = evaluate(lambda obs: np.full((len(obs), 1), action), envs, 5)
    gap, se = gap_closed(held, evaluate(PassivePolicy(setup), envs, 5), ref)
    assert abs(gap - (value - ref.passive) / (ref.controlled - ref.passive)) < 3 * se
    assert held.saturation == 0.0


# Config errors, named ---------------------------------------------------------------------------------------------
def _data(**changes):
    data = tomllib.loads(_config("o"))
    data["agents"] = [{"name": "lqr", "algorithm": f"{AGENTS}:LQRAgent"}]
    for where, value in changes.items():
        table, key = where.split("__")
        (data[table] if table == "experiment" else data[table][0])[key] = value
    return data


@pytest.mark.parametrize("changes, needle", [
    ({"experiment__steps": 0}, "experiment.steps"),
    ({"experiment__seeds": -1}, "experiment.seeds"),
    ({"experiment__budget": 5}, "budget"),
    ({"experiment__steps": 401}, "multiple of experiment.checkpoints"),
    ({"experiment__eval_episodes": 1}, "eval_episodes"),
    ({"tasks__name": "a/b"}, "tasks\\[0\\].name"),
    ({"tasks__actuator": "hydraulic"}, "hydraulic"),
    ({"tasks__T": 2.5}, "T must be a positive integer"),
    ({"tasks__colour": 1}, "colour"),
    ({"tasks__condition_distribution": "ride"}, "condition_distribution"),
    ({"agents__algorithm": "ppo2"}, "ppo2"),
    ({"agents__algorithm": "no_such_module:Agent"}, "no_such_module"),
    ({"agents__algorithm": f"{AGENTS}:Nothing"}, "Nothing"),
    ({"agents__name": "x y"}, "agents\\[0\\].name"),
    ({"agents__n_envs": 0}, "n_envs"),
    ({"agents__flavour": 1}, "flavour"),
])
def test_config_errors_are_named(changes, needle):
    with pytest.raises(ValueError, match=needle):
        control_config_from_dict(_data(**changes))


@pytest.mark.parametrize("agent, needle", [
    ({"name": "ppo", "options": {"n_step": 10}}, "n_step"),
    ({"name": "ppo", "options": {"seed": 3}}, "set by the control track"),
    ({"name": "ppo", "options": {"learning_rate": -1}}, "learning_rate"),
    ({"name": "ppo", "options": {"policy_kwargs": {"activation_fn": "sigmoid"}}}, "activation_fn"),
    ({"name": "ppo"}, "rollouts of 2048 env-steps"),  # SB3's default n_steps does not fit 200 steps a checkpoint
    ({"name": "sac", "options": {"train_freq": [1, "episode"]}}, "train_freq"),
    ({"name": "td3", "options": {"action_noise": {"kind": "pink", "sigma": 0.1}}}, "action_noise"),
    ({"name": "sac", "n_envs": 3}, "rollouts of 3 env-steps"),
])
def test_agent_options_are_checked_when_the_config_loads(agent, needle):
    data = _data()
    data["agents"] = [agent]
    with pytest.raises(ValueError, match=needle):
        control_config_from_dict(data)


def test_labels_repeat_and_the_cli_options_of_other_tracks(tmp_path, capsys):
    data = _data()
    data["agents"] *= 2
    with pytest.raises(ValueError, match="labels repeat"):
        control_config_from_dict(data)
    cfg = tmp_path / "c.toml"
    cfg.write_text(_config((tmp_path / "o").as_posix()))
    assert main(["bench", "--config", str(cfg), "--objectives", "HA"]) == exitcodes.EXIT_USAGE
    assert "--objectives does not apply to the control track" in capsys.readouterr().err
    assert main(["bench", "--config", str(cfg), "--optimizers", "dqn"]) == exitcodes.EXIT_USAGE
    assert "'dqn'" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_missing_rl_extra_is_named_before_any_run(tmp_path, capsys, monkeypatch):
    from experiments.config import extras

    monkeypatch.setattr(extras, "available", lambda m: m.split(".")[0] not in ("torch", "stable_baselines3"))
    cfg = tmp_path / "c.toml"
    cfg.write_text(_config((tmp_path / "o").as_posix()))
    assert main(["bench", "--config", str(cfg), "--no-progress"]) == exitcodes.EXIT_USAGE
    err = capsys.readouterr().err
    assert "qcar-gym[rl]" in err and "Traceback" not in err and not (tmp_path / "o").exists()


def test_the_packaged_default_config_loads():
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[2] / "experiments" / "configs" / "control.toml"
    config = control_config_from_dict(tomllib.loads(path.read_text()))
    assert {t.make_setup().actuator for t in config.tasks} == {"suspension", "semi-active"}
    assert [a.algorithm for a in config.agents] == ["ppo", "sac", "td3"] and config.seeds == 3


def test_a_single_objective_config_runs_its_control_table_after_the_sweep(tmp_path):
    """``[control]`` in a bench config: the sweep, then the control track into OUT/control with its own report,
    linked from the sweep's; the resolved config reads back with the table; --optimizers leaves it out."""
    from experiments.config import config_from_dict, read_saved_config

    out = tmp_path / "bench"
    cfg = tmp_path / "bench.toml"
    cfg.write_text(f'[experiment]\nbudget = 10\nseeds = 1\nout = "{out.as_posix()}"\n'
                   '[[problems]]\nobjective = "HA"\n[[optimizers]]\nname = "random"\n'
                   '[control]\nsteps = 200\nseeds = 1\neval_episodes = 4\ncheckpoints = 1\n'
                   f'[[control.tasks]]\nname = "susp"\nT = 100\n'
                   f'[[control.agents]]\nname = "lqr"\nalgorithm = "{AGENTS}:LQRAgent"\n')
    assert main(["bench", "--config", str(cfg), "--jobs", "1", "--no-progress", "--no-figures"]) == 0
    rows = _rows(out / "control")
    assert set(rows) == {("lqr", 0)} and int(rows[("lqr", 0)]["steps"]) == 200
    assert "[control/report.md](control/report.md)" in (out / "report.md").read_text()
    assert (out / "control" / "report.md").is_file()
    saved = read_saved_config(out)
    assert saved.control is not None and saved.control.out == (out / "control").as_posix()
    assert [a.name for a in saved.control.agents] == ["lqr"] and saved.control.master_seed == saved.master_seed
    base = {"experiment": {"budget": 10, "seeds": 1}, "problems": [{"objective": "HA"}],
            "optimizers": [{"name": "random"}]}
    with pytest.raises(ValueError, match=r"\[control\]: .*steps"):
        config_from_dict({**base, "control": {"steps": 0, "tasks": [], "agents": []}})
    with pytest.raises(ValueError, match=r"\['stepz'\] in \[control\]"):
        config_from_dict({**base, "control": {"stepz": 10}})
