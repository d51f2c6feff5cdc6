"""One fresh interpreter shared by two tests of what a new process imports (each start costs ~0.4 CPU-s).

It first imports ``optimizers`` and notes which heavy modules that loaded (tests/optimizers/test_optimizers.py: none of cma,
torch, stable-baselines3), then, with ``qcar_gym`` still not imported, makes the env through Gymnasium's
``"module:id"`` prefix and steps it once (tests/envs/test_envs.py). ``optimizers`` does not import ``qcar_gym``, so
the second check runs in the state it needs; the first one's snapshot is taken before anything else is imported.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]  # this checkout (the child imports its optimizers, qcar_gym)

_CODE = """\
import json, sys
import optimizers
heavy = sorted(m for m in ('cma', 'torch', 'stable_baselines3') if m in sys.modules)
qcar_gym_imported = 'qcar_gym' in sys.modules
import gymnasium as gym, numpy as np
env = gym.make('qcar_gym:qcar_gym/SeatSuspension-v0', objective='CF')
env.reset(seed=1)
_, r, term, trunc, info = env.step(np.zeros(4, np.float32))
print(json.dumps({'heavy': heavy, 'qcar_gym_imported_before_make': qcar_gym_imported,
                  'reward': repr(r), 'terminated': repr(term), 'truncated': repr(trunc)}))
"""


@functools.lru_cache(maxsize=1)
def fresh_interpreter_report() -> dict:
    """Run the child once per test process; its report as a dict (an AssertionError with its stderr if it failed)."""
    out = subprocess.run([sys.executable, "-c", _CODE], capture_output=True, text=True, timeout=120, check=False,
                         cwd=ROOT, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])
