"""``qcar bench``, ``qcar report``, ``qcar front`` and ``qcar dataset``: the long jobs, on one run infrastructure.

Exit statuses (constants in :mod:`qcar_gym.utils.exitcodes`), the same for every track:

* 0..63: ``qcar bench``'s number of failed runs, capped at 63 (0 when every run succeeded);
* 64: a usage or config error, a damaged input file, or a missing extra (each message names the field, file or
  extra);
* 69: the Dask scheduler cannot be reached or was lost mid-sweep (the finished runs are kept);
* 70: the report could not be written after the sweep (the runs are kept);
* 74: a local file or folder cannot be read or written (the message names the path);
* 75: the output folder is locked by another live job;
* 130: Ctrl-C; 143: SIGTERM. Either way the queued work is dropped, the running workers ended, everything finished
  kept (and summary.csv rebuilt): rerun the same command to resume.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

from qcar_gym.utils.exitcodes import EXIT_SOFTWARE

from experiments.infra.jobs import run_job

_BENCH_EXITS = ("Exit status: the number of failed runs, at most 63 (0 if none); 64 usage, config, damaged input "
                "file or missing extra; 69 Dask scheduler unreachable or lost; 70 report failed; 74 a local file or "
                "folder cannot be read or written; 75 output folder locked by another live job; 130 Ctrl-C; 143 "
                "SIGTERM.")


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


def _report(write, out_dir, figures: bool, n_runs: int, n_failed: int) -> pathlib.Path | int:
    try:
        return write(out_dir, figures=figures)
    except Exception as exc:  # noqa: BLE001 - the runs are done and kept; say what failed, distinctly
        print(f"qcar bench: {n_runs} runs done ({n_failed} failed), but the report failed: {type(exc).__name__}: "
              f"{exc}", file=sys.stderr)
        return EXIT_SOFTWARE


def cmd_bench(args: argparse.Namespace) -> int:
    """Run (or resume) a sweep of any track, rebuild summary.csv, write the report; exit = failed runs (<= 63)."""
    from experiments.config import check_extras, load_any
    from experiments.infra.sweep import MAX_EXIT_STATUS, run_track

    config, text = load_any(args.config)  # ValueError -> 64, OSError -> 74 (qcar_gym.cli.main)
    config = _narrowed(config, args)
    check_extras(config, scheduler=args.scheduler)  # MissingExtraError -> 64, before any run
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)

    def job() -> int:
        from experiments.infra.lock import output_lock

        with output_lock(pathlib.Path(config.out)):
            plain = _run_track_of(config)
            extra_failed = 0
            if plain is not None:  # the MO and control tracks: their runs, then their report
                track, write = plain
                res = run_track(track, config.out, config_data=config.to_dict(), config_text=text, jobs=jobs,
                                scheduler=args.scheduler, progress=not args.no_progress, locked=True)
                report = _report(write, res.out_dir, not args.no_figures, res.n_runs, res.n_failed)
            else:
                from experiments.tracks.single import SingleTrack

                res = run_track(SingleTrack(config), config.out, config_data=config.to_dict(), config_text=text,
                                jobs=jobs, scheduler=args.scheduler, progress=not args.no_progress, locked=True)
                if config.amortised:  # the [[amortised]] tracks, after the problem runs, on --jobs local workers
                    from experiments.tracks.amortised.track import run_amortised

                    extra_failed = run_amortised(config, progress=not args.no_progress, jobs=jobs)
                if config.control is not None:  # the [control] run, into OUT/control, with its own report
                    extra_failed += _run_embedded_control(config.control, args, jobs)
                from experiments.report.single import write_report

                report = _report(write_report, res.out_dir, not args.no_figures, res.n_runs, res.n_failed)
        if isinstance(report, int):
            return report
        print(f"{res.n_runs} runs ({res.n_skipped} already finished, {res.n_ran} run now) in {res.wall_s:.1f} s; "
              f"{res.n_failed} failed")
        if plain is None and config.amortised:
            print(f"amortised tracks: {len(config.amortised)}")
        if plain is None and (config.amortised or config.control is not None):
            print(f"amortised / control runs that failed: {extra_failed}")
        print(f"summary: {res.out_dir / 'summary.csv'}")
        print(f"report:  {report}")
        return min(res.exit_status + extra_failed, MAX_EXIT_STATUS)

    return run_job(job, "qcar bench", config.out)


def _run_embedded_control(control, args, jobs: int) -> int:
    """Run a single-objective config's ``[control]`` table (the caller holds the sweep folder's lock); the number of
    its runs that failed."""
    from experiments.infra.sweep import run_track
    from experiments.report.control import write_control_report
    from experiments.tracks.control import ControlTrack

    res = run_track(ControlTrack(control), control.out, config_data=control.to_dict(),
                    config_text="# the [control] table of ../config.toml\n", jobs=jobs, scheduler=args.scheduler,
                    progress=not args.no_progress, locked=True)
    write_control_report(res.out_dir, figures=not args.no_figures)
    print(f"control runs: {res.n_runs} ({res.n_failed} failed); report: {res.out_dir / 'report.md'}")
    return res.n_failed


def _run_track_of(config):
    """``(track, report writer)`` of an MO or control config; ``None`` for the single-objective sweep."""
    from experiments.config import ControlConfig, MOConfig

    if isinstance(config, MOConfig):
        from experiments.report.mo import write_mo_report
        from experiments.tracks.mo import MOTrack

        return MOTrack(config), write_mo_report
    if isinstance(config, ControlConfig):
        from experiments.report.control import write_control_report
        from experiments.tracks.control import ControlTrack

        return ControlTrack(config), write_control_report
    return None


def _narrowed(config, args):
    """The config with ``--optimizers/--objectives/--seeds/--budget/--out`` applied (per track)."""
    from experiments.config import ControlConfig, MOConfig, with_overrides

    if isinstance(config, MOConfig):
        return _narrow_mo(config, args)
    if isinstance(config, ControlConfig):  # --optimizers: agent labels; --budget: training env-steps
        if args.objectives:
            raise ValueError("--objectives does not apply to the control track; edit the config's [[tasks]]")
        return config.narrowed(agents=args.optimizers, seeds=args.seeds, steps=args.budget, out=args.out)
    return with_overrides(config, optimizers=args.optimizers, objectives=args.objectives, seeds=args.seeds,
                          budget=args.budget, out=args.out)


def _narrow_mo(config, args):
    """The MO config with ``--seeds/--budget/--out/--optimizers`` applied; ``--objectives`` names fronts' pairs
    and is refused (edit the config's [[fronts]])."""
    changes = {k: v for k, v in (("seeds", args.seeds), ("budget", args.budget), ("out", args.out)) if v is not None}
    if args.optimizers:
        keep = [m for m in config.methods if m.name in args.optimizers]
        if len(keep) != len(args.optimizers):
            raise ValueError(f"--optimizers {args.optimizers}; allowed: {[m.name for m in config.methods]}")
        changes["methods"] = tuple(keep)
    if args.objectives:
        raise ValueError("--objectives does not apply to the MO track; edit the config's [[fronts]]")
    return config.replace(**changes)


def cmd_report(args: argparse.Namespace) -> int:
    """Write report.md (and PNGs) for an existing output folder of any track (bad files: 64, 74)."""
    from experiments.config import MOConfig, read_saved

    config = read_saved(args.dir)
    plain = _run_track_of(config)
    if plain is not None:
        if args.ioh:
            raise ValueError("--ioh exports single-objective runs (IOHprofiler's format has one objective); this "
                             f"folder {args.dir} holds the {'MO' if isinstance(config, MOConfig) else 'control'} "
                             "track")
        print(f"report: {plain[1](args.dir, figures=not args.no_figures)}")
        return 0
    from experiments.report.single import write_report

    print(f"report: {write_report(args.dir, figures=not args.no_figures)}")
    if args.ioh:
        from experiments.report.ioh import export

        done = export(args.dir, args.ioh)
        print(f"ioh:    {done.runs} runs in {len(done.meta_files)} meta files under {args.ioh}")
    return 0


def cmd_front(args: argparse.Namespace) -> int:
    """The reference Pareto front of a pair as JSON: the shipped one unless ``--recompute`` (ε-constraint sweep)."""
    import json

    from qcar_gym.problems.fronts import check_pair, compute_front, shipped_front
    from qcar_gym.problems.registry import make_problem
    from qcar_gym.utils.settings import problem_keywords
    from qcar_gym.references.pareto import FrontOptions
    from qcar_gym.utils.fileio import atomic_write_text

    prob = make_problem(args.problem, **problem_keywords(args))
    pair = check_pair(prob, args.pair)
    options = FrontOptions(n_eps=args.n_eps, **({} if args.coverage is None else {"coverage": args.coverage}))

    def job() -> int:
        front = None if args.recompute else shipped_front(prob, pair, options)
        source = "shipped with the package"
        if front is None:
            from experiments.infra.progress import progress_bar

            fixed = {"sweep": 2 * options.n_eps, "refine": options.refine}
            with progress_bar(sum(fixed.values()), desc=f"qcar front {','.join(pair)}", disable=args.no_progress,
                              unit="solve") as bar:
                def show(event):
                    # steps of the stages before this one count in full; the gap stage's total is an estimate
                    before = {"sweep": 0, "refine": fixed["sweep"], "gaps": sum(fixed.values())}[event.stage]
                    if event.stage == "gaps":
                        bar.total = before + event.total
                    bar.n = before + event.done
                    bar.set_postfix_str(event.message[-60:], refresh=True)

                front = compute_front(prob, pair, options=options, progress=show)
            source = f"computed ({front.nfev} evaluations)"
        entry = {"problem": prob.name, "fingerprint": prob.fingerprint(), **front.to_json()}
        atomic_write_text(args.out, json.dumps(entry, indent=1) + "\n")
        print(f"{','.join(front.pair)}: {front.F.shape[0]} points, {source} -> {args.out}")
        return 0

    return run_job(job, "qcar front", args.out)


def register(subparsers) -> None:
    """Add the long jobs' subcommands (bench, report, front, dataset) to the qcar parser."""
    from experiments.cli_dataset import register as register_dataset

    p = subparsers.add_parser(
        "bench", help="run the optimiser benchmark (resumable) and write summary.csv and report.md",
        description="Run every (problem, optimiser, seed) of a config, every (front, method, seed) of an MO config "
                    "([experiment] track = \"mo\") or every (task, agent, seed) of an RL control config (track = "
                    "\"control\"). Finished runs are skipped on rerun. " + _BENCH_EXITS)
    p.add_argument("--config", default=None,
                   help="TOML config (default: the packaged experiments/configs/default.toml)")
    p.add_argument("--out", default=None, help="output folder (default: the config's experiment.out)")
    p.add_argument("--jobs", type=_positive, default=None,
                   help="local worker processes (default: the CPU count); 1 runs in-process")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask distributed scheduler address, e.g. tcp://HOST:PORT, for the runs (any track; "
                        "[[amortised]] tracks still run on --jobs local workers)")
    p.add_argument("--optimizers", type=_names, default=None, metavar="A,B",
                   help="only these optimiser labels (MO: method labels; control: agent labels)")
    p.add_argument("--objectives", type=_names, default=None, metavar="X,Y", help="only these objectives")
    p.add_argument("--seeds", type=_positive, default=None, metavar="N", help="seeds per (problem, optimiser)")
    p.add_argument("--budget", type=_positive, default=None, metavar="N",
                   help="evaluations per run (control track: training env-steps)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true",
                   help="report tables only, no PNG figures (drawing is most of a small sweep's report time)")
    p.set_defaults(func=cmd_bench)

    p = subparsers.add_parser("front", help="the reference Pareto front of two objectives (JSON): shipped, or "
                                            "recomputed", description="Write the reference Pareto front of a pair of "
                              "a problem's objectives. A front that ships with the package (same problem and "
                              "settings) is written at once; any other, or --recompute, runs the epsilon-constraint "
                              "sweep (minutes), with a progress bar.")
    p.add_argument("--problem", default="paper", help="a registered problem (default: paper)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a keyword of the problem (repeatable)")
    p.add_argument("--pair", type=_names, required=True, metavar="A,B", help="two objectives, e.g. HA,SD")
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--n-eps", type=_positive, default=30, help="epsilon values per sweep (default 30)")
    p.add_argument("--coverage", type=float, default=None, metavar="SHARE",
                   help="largest share of the front's hypervolume that its gaps may hide together (default: the "
                        "shipped fronts' setting, 0.001)")
    p.add_argument("--recompute", action="store_true", help="compute the front even when one is shipped")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_front, road_class=None, speed=None, s_max=None)

    p = subparsers.add_parser("report", help="write report.md and figures for a qcar bench output folder")
    p.add_argument("dir", help="output folder of qcar bench")
    p.add_argument("--ioh", default=None, metavar="OUT",
                   help="also export the runs for IOHprofiler's tools into OUT (single-objective folders)")
    p.add_argument("--no-figures", action="store_true", help="tables only, no PNG figures")
    p.set_defaults(func=cmd_report)
    register_dataset(subparsers)


__all__ = ["cmd_bench", "cmd_front", "cmd_report", "register"]
