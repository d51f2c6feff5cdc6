"""Start-up: ``import qcar_gym`` and ``qcar --version`` import neither numpy nor Gymnasium, and the Gymnasium ids
are registered whichever of ``qcar_gym`` and ``gymnasium`` is imported first (each check in a fresh process)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

HEAVY = ("numpy", "gymnasium", "scipy", "matplotlib", "torch")


def fresh(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_loads_nothing_heavy():
    got = fresh(f"import json, sys, qcar_gym; print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    assert got == []


def test_version_loads_nothing_heavy():
    got = fresh("import io, json, sys, contextlib\nfrom qcar_gym.cli import main\nbuf = io.StringIO()\n"
                "with contextlib.redirect_stdout(buf):\n    status = main(['--version'])\n"
                f"print(json.dumps([status, buf.getvalue(), [m for m in {HEAVY!r} if m in sys.modules]]))")
    status, printed, heavy = got
    assert status == 0 and printed.startswith("qcar-gym ") and heavy == []


@pytest.mark.parametrize("first", ["qcar_gym", "gymnasium"])
def test_the_envs_are_registered_whichever_comes_first(first):
    second = "gymnasium" if first == "qcar_gym" else "qcar_gym"
    got = fresh(f"import json, {first}, {second}\nimport gymnasium as gym, numpy as np\n"
                "ids = sorted(i for i in gym.registry if i.startswith('qcar_gym/'))\n"
                "env = gym.make('qcar_gym/SeatSuspension-v0')\nenv.reset(seed=0)\n"
                "r = env.step(np.zeros(4, np.float32))[1]\n"
                "print(json.dumps([ids, float(r), gym.__spec__.loader.__class__.__name__]))")
    ids, reward, loader = got
    import gymnasium as gym

    assert ids == sorted(i for i in gym.registry if i.startswith("qcar_gym/")) and len(ids) >= 4
    assert reward < 0 and loader == "SourceFileLoader"  # gymnasium keeps its own loader
