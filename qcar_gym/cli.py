"""The qcar command: evaluate, reproduce, reference, and the benchmark's bench and report.

Start-up is kept light: at import time this module loads argparse and json only (``qcar --version`` answers before
any parser is built); each subcommand imports what it needs when it runs (``qcar evaluate`` never loads cma,
matplotlib, torch or Dask). The benchmark
subcommands' parsers come from :mod:`experiments.cli`, imported when the parser is built (the core package never
imports ``experiments`` at module import time). Exit statuses: :mod:`qcar_gym.utils.exitcodes`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

from qcar_gym.utils.exitcodes import EXIT_IOERR, EXIT_USAGE, io_error_message

DESCRIPTION = ("qcar: evaluate a seat/suspension design, reproduce the paper's Table 1 and figures, recompute "
               "the reference optima, and run or report the optimiser benchmark.")

# argparse takes a token starting with "-" for an option unless it looks like "-3" or "-3.5"; exponents and
# "-inf" / "-nan" would be reported as "the following arguments are required". Designs are refused for what
# they are (outside the box, not finite) by the problem, so the evaluate parser accepts every float spelling.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


def _version() -> str:
    """The package's version (:data:`qcar_gym.__version__`, tested equal to the installed metadata's)."""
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


def problem_from_args(args: argparse.Namespace):
    """The problem of ``--problem`` with ``--road-class/--speed/--s-max`` and ``--set KEY=VALUE`` as its keywords."""
    from qcar_gym.problems.registry import make_problem
    from qcar_gym.utils.settings import problem_keywords

    return make_problem(args.problem, **problem_keywords(args))


def _shown_unit(unit: str) -> str:
    """A unit as printed after a value: the SI dimensionless unit ``"1"`` reads as ``(dimensionless)``."""
    return "(dimensionless)" if unit == "1" else unit


def _cmd_evaluate(args: argparse.Namespace) -> int:
    prob = problem_from_args(args)
    d = len(prob.design_names)
    if len(args.x) != d:
        raise ValueError(f"problem {prob.name!r} takes {d} design values {list(prob.design_names)}, got "
                         f"{len(args.x)}: {args.x}")
    import numpy as np

    x = np.array(args.x, dtype=float)
    m = {k: float(v[0]) for k, v in prob.evaluate(x).items()}
    g = {k: float(v[0]) for k, v in prob.constraints(x).items()}
    facts = prob.design_facts(x)
    if args.json:
        print(json.dumps({"problem": prob.name, "config": prob.to_config(),
                          "design": dict(zip(prob.design_names, x.tolist())), "metrics": m, "constraints": g,
                          **({"feasible": all(v <= 0 for v in g.values())} if g else {}), **facts,
                          "units": {k: prob.units[k] for k in (*m, *g)}}, indent=2))
        return 0
    print(prob.describe())
    for name, v, unit in zip(prob.design_names, x, prob.design_units):
        print(f"{name:>12} = {v:g} {unit}")
    for k, v in m.items():
        print(f"{k:>12} = {v:.8g} {_shown_unit(prob.units[k])}")
    for k, v in g.items():
        meaning = prob.descriptions.get(k, k)
        print(f"{k:>12} = {v:+.6g} {_shown_unit(prob.units[k])}  ({meaning} <= 0: {'ok' if v <= 0 else 'VIOLATED'})")
    if g:
        print(f"{'feasible':>12} = {'yes' if all(v <= 0 for v in g.values()) else 'no'}")
    for k, v in facts.items():
        shown = ", ".join(v) if isinstance(v, (list, tuple)) else v
        print(f"{k:>12} = {shown}" + (f" ({prob.descriptions[k]})" if k in prob.descriptions else ""))
    return 0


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
          + ", ".join(f"{n}={v:.6g}" for n, v in zip(prob.design_names, best.x)))
    print(f"wrote {len(paths)} files to {args.out}:")
    for p in paths:
        print(f"  {p}")
    return 0


def _cmd_reference(args: argparse.Namespace) -> int:
    import pathlib

    from qcar_gym.problems.store import REFERENCES_FILE, write_references
    from qcar_gym.utils.fileio import package_data_path

    package_cache = package_data_path(REFERENCES_FILE).resolve()
    target = package_cache if args.write is None else pathlib.Path(args.write).resolve()
    if target == package_cache and not args.force_package_cache:
        raise ValueError(
            f"--write: refusing to overwrite the package's shipped references {package_cache} (every install's "
            "reference optima); give --write PATH for a copy elsewhere, or --force-package-cache to replace it")
    prob = problem_from_args(args)
    path = write_references(prob, target, progress=lambda line: print(line, file=sys.stderr))
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from qcar_gym.problems.registry import problem_names

    parser = _Parser(prog="qcar", description=DESCRIPTION)
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("evaluate", help="every metric of one design, with units (and its constraint margins)",
                       description="Evaluate one design of a registered problem: every metric with its unit, each "
                                   "constraint value (<= 0 feasible) and what the problem says of the design.")
    p.add_argument("x", type=float, nargs="+", metavar="X",
                   help="the design, in the problem's order and units (quarter-car problems: K_C [N/m] C_C [N s/m] "
                        "K_S [N/m] C_S [N s/m])")
    p.add_argument("--problem", default="paper",
                   help=f"a registered problem: {', '.join(problem_names())} (default paper)")
    p.add_argument("--road-class", default=None, help="shorthand for --set road_class=... (ride: ISO 8608 A-H)")
    p.add_argument("--speed", type=float, default=None, help="shorthand for --set speed=... (ride: [m/s])")
    p.add_argument("--s-max", type=float, default=None, help="shorthand for --set s_max=... (ride: [m])")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="a keyword of the problem (repeatable; VALUE is JSON when it parses, e.g. m=80)")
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

    p = sub.add_parser("reference", help="recompute a problem's shipped reference optima",
                       description="Solve every objective of a problem (default: the paper preset) afresh and "
                                   "write them into a reference file, by problem fingerprint (seconds).")
    p.add_argument("--problem", default="paper", help="a registered problem (default paper)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a keyword of the problem (repeatable)")
    p.add_argument("--write", default=None, metavar="PATH",
                   help="reference file to write or update (default: the package's own, which needs "
                        "--force-package-cache)")
    p.add_argument("--force-package-cache", action="store_true",
                   help="allow replacing the references shipped with the package")
    p.set_defaults(func=_cmd_reference, road_class=None, speed=None, s_max=None)

    # negative numbers are values of qcar evaluate's design arguments (see _NEGATIVE_NUMBER)
    sub.choices["evaluate"]._negative_number_matcher = _NEGATIVE_NUMBER

    # The benchmark commands (bench, report) live with the runner in experiments/ (imported only now; that
    # module imports nothing heavy at import time either).
    from experiments import cli as experiments_cli

    experiments_cli.register(sub)
    from qcar_gym.reports import robust as robust_report

    robust_report.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``qcar`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv == ["--version"]:  # the one answer that needs no parser (building it imports every subcommand's module)
        print(f"qcar-gym {_version()}")
        return 0
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"qcar: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ImportError as exc:  # an optional extra that is not installed: named, with its pip command
        from qcar_gym.utils.extras import MissingExtraError

        if not isinstance(exc, MissingExtraError):
            raise
        print(f"qcar: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a local file or folder (Dask's own errors are handled by qcar bench)
        print(f"qcar: I/O error: {io_error_message(exc)}", file=sys.stderr)
        return EXIT_IOERR


if __name__ == "__main__":
    sys.exit(main())
