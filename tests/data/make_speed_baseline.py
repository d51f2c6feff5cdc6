"""Write ``tests/data/speed_baseline.npz``: the metric kernels' values before the speed work, for
``tests/test_speed_paths.py``.

    PYTHONPATH=. OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python tests/data/make_speed_baseline.py

Made at commit 4abb681 (the branch point of the speed work, before any kernel changed): the file holds the
outputs of THAT code, so that the rewritten kernels are checked against independent numbers rather than against
themselves. Running the script on a later tree would overwrite the baseline with the new code's own values; it
refuses unless ``--force`` is given.

Contents (seeded, uniform in the paper's design box; ``m`` per row uniform in the paper's condition range):

* ``X`` (300, 4) designs, ``m_rows`` (300,) driver masses, ``corners`` (16, 4) the box corners;
* ``step/<metric>``: :func:`qcar_gym.metrics.step.step_metrics` of ``X`` and the corners; ``step_m/<metric>``
  with per-row masses; ``step_h/<metric>`` at ``h = 0.05`` for ``X[:50]``; ``step_T1/<metric>`` at ``T = 1 s``
  for ``X[:50]``;
* ``bump/<metric>``, ``iso/<metric>``: :func:`qcar_gym.metrics.road.road_metrics` of ``X[:200]`` on the bump
  and the ISO 8608 C road at 20 m/s (seed 1); ``bump_m``, ``iso_m`` the first 50 with per-row masses;
* ``ride/<variance>``: :func:`qcar_gym.metrics.stationary.unit_variances` of ``X`` and the corners;
  ``ride_m/<variance>`` with per-row masses; ``ride_q/<metric>``: ``stationary_metrics`` of ``X[:100]`` with
  per-row densities and masses;
* ``*_fallback/<metric>``: the same kernels with ``COND_LIMIT = 0`` (every design through the sampled response or
  the Lyapunov solver) for ``X[:6]``;
* ``ref/<case>/<objective>/x`` and ``.../fun``: cold reference solves (paper m=80 all six objectives, bump and
  ISO road all six, ride AW_seat at m=72.5 kg, road C, 22.5 m/s);
* ``probe_lam``: ``np.linalg.eigvals`` of the corners' state matrices, to tell whether the test runs on arithmetic
  like this machine's (eigenvalues bit-identical) or another CPU/LAPACK's.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys

import numpy as np

BASE_COMMIT = "4abb681"
OUT = pathlib.Path(__file__).with_name("speed_baseline.npz")
N = 300


def designs(bounds: np.ndarray, n: int, seed: int) -> np.ndarray:
    lo, hi = bounds.T
    return lo + np.random.default_rng(seed).random((n, 4)) * (hi - lo)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="write even if HEAD is not the base commit")
    args = ap.parse_args()
    root = pathlib.Path(__file__).resolve().parents[2]
    head = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=root, capture_output=True, text=True,
                          check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "qcar_gym"], cwd=root, capture_output=True, text=True,
                           check=True).stdout.strip()
    if (head != BASE_COMMIT or dirty) and not args.force:
        sys.exit(f"HEAD is {head}{' (qcar_gym modified)' if dirty else ''}, not {BASE_COMMIT}: the baseline must "
                 "come from the code before the speed work (use --force to override)")

    import qcar_gym
    import qcar_gym.metrics.stationary as st
    import qcar_gym.model.modes as modes_module
    from qcar_gym.metrics.road import road_metrics
    from qcar_gym.metrics.step import step_metrics
    from qcar_gym.model.roads import BumpRoad, ISO8608Road
    from qcar_gym.model.state_space import state_space

    prob = qcar_gym.make_problem("paper")
    P = prob.params
    X = designs(prob.bounds, N, 20240611)
    m_rows = 50.0 + 60.0 * np.random.default_rng(99).random(N)
    corners = np.array(np.meshgrid(*prob.bounds, indexing="ij")).reshape(4, -1).T
    out: dict[str, np.ndarray] = {"X": X, "m_rows": m_rows, "corners": corners}

    def put(prefix: str, values: dict) -> None:
        for k, v in values.items():
            out[f"{prefix}/{k}"] = np.asarray(v, dtype=float)

    XC = np.vstack([X, corners])
    put("step", step_metrics(P, XC))
    put("step_m", step_metrics(P, X, None, m_rows))
    put("step_h", step_metrics(P, X[:50], 0.05))
    P1 = P.replace(T=1.0)
    put("step_T1", step_metrics(P1, X[:50]))
    z_bump = BumpRoad().profile(P.t, P.h)
    z_iso = ISO8608Road(road_class="C", speed=20.0, seed=1).profile(P.t, P.h)
    put("bump", road_metrics(P, X[:200], z_bump))
    put("bump_m", road_metrics(P, X[:50], z_bump, m_rows[:50]))
    put("iso", road_metrics(P, X[:200], z_iso))
    put("iso_m", road_metrics(P, X[:50], z_iso, m_rows[:50]))
    put("ride", st.unit_variances(P, XC))
    put("ride_m", st.unit_variances(P, X, m_rows))
    q_rows = st.road_velocity_density("C", 25.0) * (0.25 + 2.0 * np.random.default_rng(7).random(100))
    out["q_rows"] = q_rows
    put("ride_q", st.stationary_metrics(P, X[:100], q_rows, m_rows[:100]))

    limit = modes_module.COND_LIMIT
    modes_module.COND_LIMIT = 0.0
    st.COND_LIMIT = 0.0
    try:
        put("step_fallback", step_metrics(P, X[:6]))
        put("bump_fallback", road_metrics(P, X[:6], z_bump))
        put("ride_fallback", st.unit_variances(P, X[:6]))
    finally:
        modes_module.COND_LIMIT = limit
        st.COND_LIMIT = limit

    A, _ = state_space(P, corners)
    out["probe_lam"] = np.linalg.eigvals(A)

    cases = {
        "paper_m80": qcar_gym.make_problem("paper", m=80.0),
        "bump": qcar_gym.make_problem("paper", road="bump"),
        "iso": qcar_gym.make_problem("paper", road="iso8608",
                                     road_kwargs={"road_class": "C", "speed": 20.0, "seed": 1}),
    }
    for case, p in cases.items():
        p.reference("mixed")  # the ideal point (five objectives, one grid), then J_mixed
        for k in ("HA", "CF", "SD", "TD", "SMA", "mixed"):
            r = p.reference(k)
            out[f"ref/{case}/{k}/x"], out[f"ref/{case}/{k}/fun"] = r.x, np.array(r.fun)
        print(case, "solved", flush=True)
    ride = qcar_gym.make_problem("ride", m=72.5, road_class="C", speed=22.5)
    r = ride.solve_reference("AW_seat")
    out["ref/ride/AW_seat/x"], out["ref/ride/AW_seat/fun"] = r.x, np.array(r.fun)
    out["commit"] = np.array(head)
    np.savez_compressed(OUT, **out)
    print(f"wrote {OUT} ({len(out)} arrays) at commit {head}")


if __name__ == "__main__":
    main()
