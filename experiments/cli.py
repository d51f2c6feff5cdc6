"""qcar bench and qcar report (the benchmark runner and its report).

Exit statuses of qcar bench (constants in :mod:`qcar_gym.utils.exitcodes`):

* 0..63: the number of failed runs, capped at 63 (0 when every run succeeded);
* 64: a usage or config error, or a damaged input file (each message names the field or file);
* 69: the Dask scheduler cannot be reached or was lost mid-sweep (the finished runs are kept);
* 70: the report could not be written after the sweep (the runs are kept);
* 74: a local file or folder cannot be read or written (the message names the path);
* 75: the output folder is locked by another live sweep;
* 130: Ctrl-C; 143: SIGTERM. Either way the queued runs are dropped, the running ones ended, every finished one
  kept and summary.csv rebuilt: rerun the same command to resume.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys

from qcar_gym.utils.exitcodes import (
    EXIT_INTERRUPTED,
    EXIT_IOERR,
    EXIT_SOFTWARE,
    EXIT_TEMPFAIL,
    EXIT_TERMINATED,
    EXIT_UNAVAILABLE,
)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds exactly like Ctrl-C (a KeyboardInterrupt)."""


def _raise_terminated(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the clean-up short
    raise Terminated()


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """While the block runs, SIGTERM raises :class:`Terminated` (only possible in the main thread)."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: leave SIGTERM alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _io_message(exc: OSError) -> str:
    from qcar_gym.cli import io_error_message

    return io_error_message(exc)


def cmd_bench(args: argparse.Namespace) -> int:
    """Run (or resume) a sweep, rebuild summary.csv, write the report; exit status = failed runs (<= 63)."""
    from .config import load_config, with_overrides
    from .runner import MAX_EXIT_STATUS, ClusterUnavailable, OutputLocked, run_sweep

    if args.config is not None:  # a multi-objective config ([experiment] track = "mo") runs the MO track
        from .mo_runner import cmd_bench_mo, is_mo_config, load_toml

        text, data = load_toml(args.config)
        if is_mo_config(data):
            return cmd_bench_mo(args, text, data)
    config, text = load_config(args.config)  # ValueError -> 64, OSError -> 74 (qcar_gym.cli.main)
    config = with_overrides(config, optimizers=args.optimizers, objectives=args.objectives, seeds=args.seeds,
                            budget=args.budget, out=args.out)
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    try:
        with _sigterm_as_interrupt():
            result = run_sweep(config, jobs=jobs, scheduler=args.scheduler, progress=not args.no_progress,
                               config_text=text)
            n_amortised_failed = 0
            if config.amortised:  # the [[amortised]] tracks, after the problem runs, on --jobs local workers
                from .amortised import run_amortised

                n_amortised_failed = run_amortised(config, progress=not args.no_progress, jobs=jobs)
    except KeyboardInterrupt as exc:
        what = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        print(f"qcar bench: {what}; finished runs are kept in {config.out} and listed in summary.csv: rerun the "
              "same command to resume", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    except ClusterUnavailable as exc:
        print(f"qcar bench: unreachable cluster: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    except OutputLocked as exc:
        print(f"qcar bench: {exc}", file=sys.stderr)
        return EXIT_TEMPFAIL
    except OSError as exc:
        print(f"qcar bench: I/O error: {_io_message(exc)}", file=sys.stderr)
        return EXIT_IOERR
    from .report import write_report  # matplotlib and scipy.stats load only now, when a report is written

    try:
        report = write_report(result.out_dir, figures=not args.no_figures)
    except Exception as exc:  # noqa: BLE001 - the runs are done and kept; say what failed, distinctly
        print(f"qcar bench: {result.n_runs} runs done ({result.n_failed} failed), but the report failed: "
              f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_SOFTWARE
    print(f"{result.n_runs} runs ({result.n_skipped} already finished, {result.n_ran} run now) in "
          f"{result.wall_s:.1f} s; {result.n_failed} failed")
    if config.amortised:
        print(f"amortised tracks: {len(config.amortised)}; {n_amortised_failed} method run(s) failed")
    print(f"summary: {result.out_dir / 'summary.csv'}")
    print(f"report:  {report}")
    return min(result.exit_status + n_amortised_failed, MAX_EXIT_STATUS)


def cmd_report(args: argparse.Namespace) -> int:
    """Write report.md (and PNGs) for an existing output folder (bad files: 64, unwritable folder: 74)."""
    import json
    import pathlib

    from .report import write_report

    cfg = pathlib.Path(args.dir) / "config.json"
    if cfg.exists() and json.loads(cfg.read_text()).get("experiment", {}).get("track") == "mo":
        from .mo_report import write_mo_report

        print(f"report: {write_mo_report(args.dir, figures=not args.no_figures)}")
        return 0

    print(f"report: {write_report(args.dir, figures=not args.no_figures)}")
    if args.ioh:
        from .ioh_export import export

        done = export(args.dir, args.ioh)
        print(f"ioh:    {done.runs} runs in {len(done.meta_files)} meta files under {args.ioh}")
    return 0


_BENCH_EXITS = ("Exit status: the number of failed runs, at most 63 (0 if none); 64 usage, config or damaged "
                "input file; 69 Dask scheduler unreachable or lost; 70 report failed; 74 a local file or folder "
                "cannot be read or written; 75 output folder locked by another live sweep; 130 Ctrl-C; "
                "143 SIGTERM.")


def cmd_front(args: argparse.Namespace) -> int:
    """Compute a reference Pareto front (ε-constraint sweep) and write it as JSON."""
    import json

    import qcar_gym
    from qcar_gym.utils.fileio import atomic_write_text
    from qcar_gym.references.pareto import FrontOptions, compute_front

    prob = qcar_gym.make_problem(args.problem)
    front = compute_front(prob, args.pair, options=FrontOptions(n_eps=args.n_eps),
                          progress=None if args.no_progress else (lambda s: print(s, file=sys.stderr)))
    entry = {"problem": args.problem, "fingerprint": prob.fingerprint(), **front.to_json()}
    atomic_write_text(args.out, json.dumps(entry, indent=1) + "\n")
    print(f"{','.join(front.pair)}: {front.F.shape[0]} points ({front.nfev} evaluations) -> {args.out}")
    return 0


def register(subparsers) -> None:
    """Add the benchmark's subcommands (bench, report) to the qcar parser."""
    p = subparsers.add_parser(
        "bench", help="run the optimiser benchmark (resumable) and write summary.csv and report.md",
        description="Run every (problem, optimiser, seed) of a config. Finished runs are skipped on rerun. "
                    + _BENCH_EXITS)
    p.add_argument("--config", default=None,
                   help="TOML config (default: the packaged experiments/configs/default.toml)")
    p.add_argument("--out", default=None, help="output folder (default: the config's experiment.out)")
    p.add_argument("--jobs", type=_positive, default=None,
                   help="local worker processes (default: the CPU count); 1 runs in-process; [[amortised]] "
                        "tracks run their pieces on as many")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask distributed scheduler address, e.g. tcp://HOST:PORT (overrides --jobs for the problem "
                        "runs; [[amortised]] tracks still run on --jobs local workers)")
    p.add_argument("--optimizers", type=_names, default=None, metavar="A,B", help="only these optimiser labels")
    p.add_argument("--objectives", type=_names, default=None, metavar="X,Y", help="only these objectives")
    p.add_argument("--seeds", type=_positive, default=None, metavar="N", help="seeds per (problem, optimiser)")
    p.add_argument("--budget", type=_positive, default=None, metavar="N", help="evaluations per run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true",
                   help="report tables only, no PNG figures (drawing is most of a small sweep's report time)")
    p.set_defaults(func=cmd_bench)

    p = subparsers.add_parser("front", help="compute a reference Pareto front of two objectives (JSON)")
    p.add_argument("--problem", default="paper", help="problem name of qcar_gym.make_problem (default: paper)")
    p.add_argument("--pair", type=_names, required=True, metavar="A,B", help="two objectives, e.g. HA,SD")
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--n-eps", type=_positive, default=30, help="epsilon values per sweep (default 30)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_front)

    p = subparsers.add_parser("report", help="write report.md and figures for a qcar bench output folder")
    p.add_argument("dir", help="output folder of qcar bench")
    p.add_argument("--ioh", default=None, metavar="OUT", help="also export the runs for IOHanalyzer into OUT")
    p.add_argument("--no-figures", action="store_true", help="tables only, no PNG figures")
    p.set_defaults(func=cmd_report)


__all__ = ["Terminated", "cmd_bench", "cmd_front", "cmd_report", "register"]
