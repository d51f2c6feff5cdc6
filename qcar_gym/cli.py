"""The qcar command: evaluate, reproduce, reference, and the benchmark's bench and report.

Start-up is kept light: at import time this module loads argparse, json and numpy only; each subcommand imports
what it needs when it runs (``qcar evaluate`` never loads cma, matplotlib, torch or Dask). The benchmark
subcommands' parsers come from :mod:`experiments.cli`, imported when the parser is built (the core package never
imports ``experiments`` at module import time). Exit statuses: :mod:`qcar_gym.utils.exitcodes`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

import numpy as np

from qcar_gym.utils.exitcodes import EXIT_IOERR, EXIT_USAGE

DESCRIPTION = ("qcar: evaluate a seat/suspension design, reproduce the paper's Table 1 and figures, recompute "
               "the reference optima, and run or report the optimiser benchmark.")

# argparse takes a token starting with "-" for an option unless it looks like "-3" or "-3.5"; exponents and
# "-inf" / "-nan" would be reported as "the following arguments are required". Designs are refused for what
# they are (outside the box, not finite) by the problem, so the evaluate parser accepts every float spelling.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("qcar-gym")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        from qcar_gym import __version__

        return __version__


class _VersionAction(argparse.Action):
    """``--version``: reads the installed version only when asked (a metadata lookup costs milliseconds on every
    parse otherwise)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the program's version number and exit"):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        parser._print_message(f"qcar-gym {_version()}\n", sys.stdout)
        parser.exit()


class _Parser(argparse.ArgumentParser):
    """argparse with qcar's usage exit status (argparse's own is 2, a valid count of failed runs)."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from qcar_gym.problems.paper.problem import make_problem

    x = np.array([args.k_c, args.c_c, args.k_s, args.c_s], dtype=float)
    scenario = {"road_class": args.road_class, "speed": args.speed, "s_max": args.s_max}
    given = sorted(f"--{k.replace('_', '-')}" for k, v in scenario.items() if v is not None)
    if args.problem == "paper":
        if given:
            raise ValueError(f"{', '.join(given)} apply to --problem ride only")
        from qcar_gym.metrics.definitions import METRIC_UNITS

        prob = make_problem("paper")
        m = {k: float(v[0]) for k, v in prob.evaluate(x).items()}
        units = {k: METRIC_UNITS[k] for k in m}
        if args.json:
            print(json.dumps({"problem": "paper", "design": dict(zip(prob.names, x.tolist())), "metrics": m,
                              "units": units}, indent=2))
            return 0
        _print_design(prob.names, x)
        for k, v in m.items():
            print(f"{k:>12} = {v:.8g} {units[k]}")
        return 0
    prob = make_problem("ride", **{k: v for k, v in scenario.items() if v is not None})
    m = {k: float(v[0]) for k, v in prob.evaluate(x).items()}
    g = {k: float(v[0]) for k, v in prob.constraints(x).items()}
    feasible = all(v <= 0 for v in g.values())
    labels = list(prob.comfort(x)[0])
    if args.json:
        print(json.dumps({"problem": "ride", "scenario": prob.scenario.to_dict(),
                          "design": dict(zip(prob.names, x.tolist())), "metrics": m,
                          "constraints": g, "feasible": feasible, "comfort": labels,
                          "units": {k: prob.units[k] for k in (*m, *g)}}, indent=2))
        return 0
    sc = prob.scenario
    print(f"ride problem: ISO 8608 class {sc.road_class} road at {sc.speed:g} m/s, working space s_max = "
          f"{sc.s_max:g} m (stationary RMS values)")
    _print_design(prob.names, x)
    for k, v in m.items():
        print(f"{k:>12} = {v:.6g} {prob.units[k]}")
    explain = {"rattle": "3 SD_rms - s_max", "road_holding": "DTL - 1/3"}
    for k, v in g.items():
        state = "ok" if v <= 0 else "VIOLATED"
        print(f"{k:>12} = {v:+.6g} {prob.units[k]}  ({explain[k]} <= 0: {state})")
    print(f"{'feasible':>12} = {'yes' if feasible else 'no'}")
    print(f"{'comfort':>12} = {', '.join(labels)} (ISO 2631-1 Annex C, from AW_seat)")
    return 0


def _print_design(names, x) -> None:
    from qcar_gym.model.params import DESIGN_UNITS

    for name, v, unit in zip(names, x, DESIGN_UNITS):
        print(f"{name:>12} = {v:g} {unit}")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from qcar_gym.reports.reproduce import reproduce

    paths = reproduce(args.out)
    print(f"wrote {len(paths)} files to {args.out}:")
    for p in paths:
        print(f"  {p}")
    return 0


def _cmd_ride(args: argparse.Namespace) -> int:
    from qcar_gym.problems.ride.problem import make_ride_problem
    from qcar_gym.reports.ride_figures import ride_figures

    scenario = {k: v for k, v in (("road_class", args.road_class), ("speed", args.speed), ("s_max", args.s_max))
                if v is not None}
    prob = make_ride_problem(**scenario)
    paths = ride_figures(args.out, prob, seed=args.seed)
    best = prob.reference("AW_seat")
    labels = ", ".join(prob.comfort(best.x)[0])
    print(f"constrained AW_seat optimum: {best.fun:.6g} m/s^2 ({labels}) at "
          + ", ".join(f"{n}={v:.6g}" for n, v in zip(prob.names, best.x)))
    print(f"wrote {len(paths)} files to {args.out}:")
    for p in paths:
        print(f"  {p}")
    return 0


def _cmd_reference(args: argparse.Namespace) -> int:
    import pathlib

    from qcar_gym.problems.paper.problem import _CACHE_FILE, write_reference_cache
    from qcar_gym.utils.fileio import package_data_path

    package_cache = package_data_path(_CACHE_FILE).resolve()
    target = package_cache if args.write is None else pathlib.Path(args.write).resolve()
    if target == package_cache and not args.force_package_cache:
        raise ValueError(
            f"--write: refusing to overwrite the package's reference cache {package_cache} (every install's "
            "reference optima); give --write PATH for a copy elsewhere, or --force-package-cache to replace it")
    path = write_reference_cache(target)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="qcar", description=DESCRIPTION)
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("evaluate", help="every metric of one design, with units (paper: step road; ride: "
                                        "random road, constraint margins and comfort label)")
    for name, unit in (("k_c", "N/m"), ("c_c", "N s/m"), ("k_s", "N/m"), ("c_s", "N s/m")):
        p.add_argument(name, type=float, help=f"{name} [{unit}]")
    p.add_argument("--problem", choices=("paper", "ride"), default="paper",
                   help="paper (default: step road, J_mixed) or ride (ISO 8608 road, ISO 2631-1 comfort)")
    p.add_argument("--road-class", default=None, help="ride: ISO 8608 road class A-H (default C)")
    p.add_argument("--speed", type=float, default=None, help="ride: driving speed [m/s] (default 25)")
    p.add_argument("--s-max", type=float, default=None, help="ride: suspension working space [m] (default 0.035)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("reproduce", help="regenerate the paper's Table 1 and Figs. 2-6")
    p.add_argument("--out", default="paper_out", help="output folder (default: paper_out)")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("ride", help="figures of the random-road ride problem (seat PSD with Wk, comfort vs "
                                    "rattle space, weighted head acceleration)")
    p.add_argument("--out", default="ride_out", help="output folder (default: ride_out)")
    p.add_argument("--road-class", default=None, help="ISO 8608 road class A-H (default C)")
    p.add_argument("--speed", type=float, default=None, help="driving speed [m/s] (default 25)")
    p.add_argument("--s-max", type=float, default=None, help="suspension working space [m] (default 0.035)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random designs and the sampled road (0)")
    p.set_defaults(func=_cmd_ride)

    p = sub.add_parser("reference", help="recompute the paper preset's ideal point and reference optima",
                       description="Recompute the paper preset's reference optima (minutes) and write them as a "
                                   "reference cache file.")
    p.add_argument("--write", default=None, metavar="PATH",
                   help="cache file to write (default: the package's own, which needs --force-package-cache)")
    p.add_argument("--force-package-cache", action="store_true",
                   help="allow replacing the reference cache installed with the package")
    p.set_defaults(func=_cmd_reference)

    # negative numbers are values of qcar evaluate's design arguments (see _NEGATIVE_NUMBER)
    sub.choices["evaluate"]._negative_number_matcher = _NEGATIVE_NUMBER

    # The benchmark commands (bench, report) live with the runner in experiments/ (imported only now; that
    # module imports nothing heavy at import time either).
    from experiments import cli as experiments_cli

    experiments_cli.register(sub)
    from experiments import dataset_cli

    dataset_cli.register(sub)
    from qcar_gym.reports import robust as robust_report

    robust_report.register(sub)
    return parser


def io_error_message(exc: OSError) -> str:
    """An ``OSError`` as one line that names the path (``filename``) it concerns."""
    paths = " -> ".join(str(p) for p in (exc.filename, exc.filename2) if p is not None)
    reason = exc.strerror or str(exc)
    return f"{paths}: {reason}" if paths else reason


def main(argv: list[str] | None = None) -> int:
    """Run ``qcar`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"qcar: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a local file or folder (Dask's own errors are handled by qcar bench)
        print(f"qcar: I/O error: {io_error_message(exc)}", file=sys.stderr)
        return EXIT_IOERR


if __name__ == "__main__":
    sys.exit(main())
