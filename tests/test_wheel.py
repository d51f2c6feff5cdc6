"""The package as users get it: a wheel built from this checkout, installed into a fresh virtual environment with
no repository beside it, finds every shipped reference, dataset, front and config, and its commands run.

The fresh environment has its own site-packages holding only the wheel; the test environment's site-packages is
added after it as a plain path (for numpy, gymnasium, ...), where this checkout's editable install does not
activate (its ``.pth`` hook is not processed there), so ``qcar_gym``, ``optimizers`` and ``experiments`` can only
come from the wheel. Every command runs with a scratch folder as its working directory.
"""

from __future__ import annotations

import json
import os
import pathlib
import site
import subprocess
import sys
import sysconfig
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

PROBE = r"""
import json, sys
import numpy as np
import gymnasium as gym
import qcar_gym, optimizers, experiments
from qcar_gym.problems.fronts import shipped_front
from qcar_gym.problems.store import shipped_datasets

out = {"files": [m.__file__ for m in (qcar_gym, optimizers, experiments)]}
refs = {}
for name in qcar_gym.problem_names():
    prob = qcar_gym.make_problem(name)

    def refuse(objective, name=name):
        raise RuntimeError(f"{name} {objective}: solved, not found")

    prob._solve_reference = refuse  # only what ships (or is memoised from what ships) may answer
    for objective in prob.objective_names:
        try:
            refs[f"{name}:{objective}"] = float(prob.reference(objective).fun)
        except RuntimeError:
            pass
out["references"] = refs
out["fronts"] = {f"{name}:{','.join(pair)}": shipped_front(qcar_gym.make_problem(name), pair) is not None
                 for name in qcar_gym.problem_names() for pair in qcar_gym.make_problem(name).front_pairs}
out["datasets"] = sorted(f"{d.card['problem']}:{d.card['objective']}" for d in shipped_datasets())
steps = {}
for env_id in sorted(i for i in gym.registry if i.startswith("qcar_gym/")):
    env = gym.make(env_id)
    env.reset(seed=0)
    _, r, *_ = env.step(env.action_space.sample())
    steps[env_id] = bool(np.all(np.isfinite(r)))
    env.close()
out["envs"] = steps
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(python, env, scratch)``: the fresh environment's interpreter, its environment variables, a cwd."""
    tmp = tmp_path_factory.mktemp("wheel")
    dist = tmp / "dist"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(dist), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    (wheel,) = dist.glob("qcar_gym-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert not any(n.startswith(("tests/", "docs/", "experiments/scripts/")) for n in names)
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", purelib,
                              str(wheel)], capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr
    deps = [p for p in [*site.getsitepackages(), sysconfig.get_paths()["purelib"]] if os.path.isdir(p)]
    (pathlib.Path(purelib) / "zz_test_dependencies.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(PYTHONWARNINGS="ignore", MPLBACKEND="Agg", OMP_NUM_THREADS="1")
    scratch = tmp / "scratch"
    scratch.mkdir()
    return python, env, scratch


def run(installed, *args, timeout=600):
    python, env, scratch = installed
    return subprocess.run([str(python), *args], capture_output=True, text=True, timeout=timeout, cwd=scratch,
                          env=env)


def qcar(installed, *argv):
    """The ``qcar`` console script of the wheel's entry-point metadata, called with ``argv``."""
    code = ("import sys; from importlib.metadata import distribution; "
            "(ep,) = [e for e in distribution('qcar-gym').entry_points if e.name == 'qcar']; "
            f"sys.exit(ep.load()({list(argv)!r}))")
    return run(installed, "-c", code)


def test_the_wheel_finds_everything_the_checkout_ships(installed):
    import gymnasium as gym

    import qcar_gym
    from qcar_gym.problems.fronts import shipped_front
    from qcar_gym.problems.store import shipped_datasets

    out = run(installed, "-c", PROBE)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert not any(str(ROOT) in f for f in got["files"]), got["files"]  # the wheel's modules, not the checkout's
    # the same shipped answers as in this checkout
    for key, value in got["references"].items():
        name, objective = key.split(":")
        assert value == qcar_gym.make_problem(name).reference(objective).fun
    assert "paper:HA" in got["references"] and "paper:mixed" in got["references"]
    assert got["fronts"] == {f"{n}:{','.join(p)}": shipped_front(qcar_gym.make_problem(n), p) is not None
                             for n in qcar_gym.problem_names() for p in qcar_gym.make_problem(n).front_pairs}
    assert all(got["fronts"].values())
    assert got["datasets"] == sorted(f"{d.card['problem']}:{d.card['objective']}" for d in shipped_datasets())
    assert len(got["datasets"]) >= 2
    assert set(got["envs"]) == {i for i in gym.registry if i.startswith("qcar_gym/")} and all(got["envs"].values())


def test_the_wheels_commands_run(installed):
    _, _, scratch = installed
    out = qcar(installed, "--version")
    assert out.returncode == 0 and "qcar-gym" in out.stdout + out.stderr
    out = qcar(installed, "evaluate", "2500", "300", "12000", "1400", "--problem", "ride")
    assert out.returncode == 0, out.stderr
    assert "AW_seat" in out.stdout and "feasible" in out.stdout
    out = qcar(installed, "reproduce", "--out", "paper")
    assert out.returncode == 0, out.stderr
    assert (scratch / "paper" / "table1.md").is_file()


def test_a_bench_from_the_wheel_uses_the_shipped_data(installed):
    """The packaged MO config's fronts (shipped: no recomputation) and a single-objective sweep with the shipped
    references and an amortised dataset baseline, each in a few seconds."""
    _, _, scratch = installed
    (scratch / "tiny.toml").write_text(
        '[experiment]\nbudget = 20\nseeds = 1\nout = "tiny"\n'
        '[[problems]]\nobjective = "HA"\n[[problems]]\nproblem = "ride"\nobjective = "AW_seat"\n'
        '[[optimizers]]\nname = "random"\n'
        '[[amortised]]\nname = "abc"\nproblem = "ride"\ntest_size = 2\nbudget = 40\nmethods = ["dataset"]\n'
        'dataset_sizes = [1, 4]\n')
    out = qcar(installed, "bench", "--config", "tiny.toml", "--jobs", "1", "--no-progress", "--no-figures")
    assert out.returncode == 0, out.stderr + out.stdout
    assert (scratch / "tiny" / "summary.csv").is_file() and (scratch / "tiny" / "report.md").is_file()
    code = ("import sys, importlib.resources as r; "
            "sys.stdout.write(str(r.files('experiments').joinpath('configs', 'mo.toml')))")
    mo = run(installed, "-c", code).stdout.strip()
    assert mo and str(ROOT) not in mo
    out = qcar(installed, "bench", "--config", mo, "--budget", "30", "--seeds", "1", "--out", "mo", "--jobs", "1",
               "--no-progress", "--no-figures", "--optimizers", "random")
    assert out.returncode == 0, out.stderr + out.stdout
    assert "Reference front" in (scratch / "mo" / "report.md").read_text()
