"""The baselines' expected episode returns, exact and Monte Carlo, per actuator: the table of ``docs/control.md``.

    python -m qcar_gym.reports.control_table [--episodes 1000] [--seed 0] [--skyhook-grid]

For each configuration (actuator, observation) at the nominal condition and every baseline of
:func:`qcar_gym.control.policies.baselines`: the exact expected return (linear closed loops; a clipping law's
unclipped value), the Monte Carlo mean return over ``--episodes`` episodes of the vector env with its standard
error, the saturation fraction, and the exact stationary cost per step where the law is linear. Reference rows:
the finite-horizon optimum (with the state: Riccati recursion; with the sensors: LQG, and the LQG with the
stationary filter from the start), and for the semi-active damper the unconstrained active optimum (a bound for
every damper law).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from qcar_gym.control.evaluate import exact_return, monte_carlo_return, stationary_cost
from qcar_gym.control.policies import LQGPolicy, baselines
from qcar_gym.control.riccati import (finite_horizon_lqg, finite_horizon_lqr, linear_feedback_cost, lq_model, lqg,
                                      lqg_cost, lqr, slowest_mode)
from qcar_gym.control.setup import ControlSetup

#: The configurations of the table: (actuator, observation).
CONFIGURATIONS: tuple[tuple[str, str], ...] = (("suspension", "state"), ("seat", "state"), ("semi-active", "state"),
                                               ("suspension", "sensors"), ("seat", "sensors"))


def returns_table(actuator: str, observation: str, *, episodes: int, seed: int, **setup_kwargs) -> list[dict]:
    """Rows ``{"policy", "exact", "mc_mean", "mc_se", "saturation", "stationary_cost"}`` (``None`` where a value
    does not exist) for one configuration."""
    from qcar_gym.envs.control import SeatSuspensionControlVectorEnv

    envs = SeatSuspensionControlVectorEnv(episodes, actuator=actuator, observation=observation, **setup_kwargs)
    setup = envs.setup
    rows = []
    for policy in baselines(setup):
        mc = monte_carlo_return(envs, policy, seed=seed)
        station = stationary_cost(policy)
        if isinstance(policy, LQGPolicy):
            station = lqg(policy.lq).average_cost
        rows.append({"policy": policy.name, "exact": exact_return(policy), "mc_mean": mc.mean, "mc_se": mc.se,
                     "saturation": mc.saturation_fraction, "stationary_cost": station})
    lq = lq_model(setup.nominal_plant, setup.sensor_noise)
    if observation == "sensors":
        sol = lqg(lq)
        rows.append(_bound("LQG with the stationary filter from the start", -lqg_cost(lq, sol.lqr.K, sol.kalman.L,
                                                                                     setup.T), sol.average_cost))
        rows.append(_bound("optimum with the sensors (finite-horizon LQG)", -finite_horizon_lqg(lq, setup.T),
                           sol.average_cost))
    else:
        fh = finite_horizon_lqr(lq, setup.T)
        name = ("bound: unconstrained active optimum (finite-horizon LQR)" if setup.semi_active
                else "optimum (finite-horizon LQR)")
        rows.append(_bound(name, -fh.expected_cost, lqr(lq).average_cost))
    return rows


def _bound(name: str, exact: float, station: float) -> dict:
    return {"policy": name, "exact": exact, "mc_mean": None, "mc_se": None, "saturation": None,
            "stationary_cost": station}


def _fmt(v, spec: str) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def format_rows(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    out = ["| policy | exact E[return] | Monte Carlo return (± SE) | saturation | stationary cost / step |",
           "|---|---:|---:|---:|---:|"]
    for r in rows:
        mc = "" if r["mc_mean"] is None else f"{r['mc_mean']:.2f} ± {r['mc_se']:.2f}"
        out.append(f"| {r['policy']} | {_fmt(r['exact'], '.2f')} | {mc} | {_fmt(r['saturation'], '.2%')} | "
                   f"{_fmt(r['stationary_cost'], '.5f')} |")
    return "\n".join(out)


def skyhook_grid(gains=(0.0, 250.0, 500.0, 1000.0, 1500.0, 2500.0, 4000.0)) -> str:
    """Exact stationary cost per step of the active suspension skyhook ``u = -c_sky z_s'`` (unclipped) at the
    nominal condition, per gain [N s/m]."""
    from qcar_gym.model.state_space import IS

    setup = ControlSetup()
    lq = lq_model(setup.nominal_plant, setup.sensor_noise)
    lines = ["| c_sky [N s/m] | stationary cost / step |", "|---:|---:|"]
    for c in gains:
        K = np.zeros(16)
        K[4 + IS] = c
        lines.append(f"| {c:.0f} | {linear_feedback_cost(lq, K):.5f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=1000, help="Monte Carlo episodes per policy (one per sub-env)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skyhook-grid", action="store_true", help="also the active skyhook's cost over its gain")
    args = ap.parse_args(argv)
    s = ControlSetup()
    print(f"nominal condition: m = {s.m} kg, road class {s.road_class}, {s.speed} m/s, s_max = {s.s_max} m; "
          f"design (k_c, c_c, k_s, c_s) = ({', '.join(f'{v:.6g}' for v in s.design)}); dt = {s.dt} s, T = {s.T}; "
          f"rho_sd = {s.rho_sd}, rho_td = {s.rho_td}, rho_u = {s.rho_u}, u_ref = {s.u_ref} N; "
          f"{args.episodes} episodes per Monte Carlo row, seed {args.seed}")
    for actuator, observation in CONFIGURATIONS:
        print(f"\n### actuator={actuator!r}, observation={observation!r}\n")
        if observation == "sensors":
            setup = ControlSetup(actuator=actuator, observation=observation)
            lq = lq_model(setup.nominal_plant, setup.sensor_noise)
            kf = lqg(lq).kalman
            print(f"slowest mode of the stationary filter's estimation error: |lambda| = "
                  f"{slowest_mode((np.eye(16) - kf.L @ lq.C) @ lq.Phi):.6f} per step\n")
        print(format_rows(returns_table(actuator, observation, episodes=args.episodes, seed=args.seed)))
    if args.skyhook_grid:
        print("\n### active suspension skyhook, exact stationary cost by gain\n")
        print(skyhook_grid())


if __name__ == "__main__":
    main()
