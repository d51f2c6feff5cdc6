"""``qcar dataset``: the reference optimum at many conditions, written as CSV/Parquet with a JSON card.

Exit status: 0, or the number of conditions whose solve failed (at most 63; the others are kept), or the
statuses every long job shares (64 usage, 74 I/O, 75 locked folder, 130 Ctrl-C, 143 SIGTERM).

Example: ``qcar dataset --problem ride --n 256 --seed 0 --out DIR`` (seeded uniform conditions) or
``qcar dataset --problem ride --grid --levels m=5,speed=6 --out DIR``; ``--config FILE`` reads a ``[dataset]``
table and the flags override it; ``--jobs N`` solves conditions on N worker processes. Ctrl-C keeps every finished
row: rerun the same command to resume. ``--package`` rebuilds a dataset shipped inside the package (with the
sampling its card records).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from experiments.infra.jobs import run_job


def _levels(text: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or not name:
            raise argparse.ArgumentTypeError(f"expected NAME=COUNT[,NAME=COUNT...], got {text!r}")
        if name in out:
            raise argparse.ArgumentTypeError(f"--levels names {name!r} twice in {text!r}; give each condition once")
        try:
            out[name] = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--levels {name}={value!r}: COUNT must be an integer") from None
    return out


def _shipped_folder(problem: str) -> tuple[pathlib.Path, dict]:
    """The package folder and card of the shipped dataset of ``problem``."""
    import json

    from qcar_gym.utils.fileio import package_data_path

    root = package_data_path("datasets")
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        card = json.loads((folder / "card.json").read_text())
        if card["problem"] == problem:
            return folder, card
    raise ValueError(f"--package: no dataset of problem {problem!r} ships with the package")


def cmd_dataset(args: argparse.Namespace) -> int:
    from qcar_gym.problems.dataset_io import read_dataset

    from experiments.config import DatasetConfig, Table, load_dataset_config, thaw
    from experiments.infra.sweep import MAX_EXIT_STATUS
    from experiments.tracks.dataset import DatasetIncomplete, build_dataset

    cfg = load_dataset_config(args.config) if args.config else DatasetConfig()
    grid = args.grid or args.package or args.levels is not None
    if grid and args.n is not None:
        raise ValueError("--n is the number of conditions of a uniform sample; a grid (--grid, --levels, "
                         "--package) has the product of its --levels: give one or the other")
    if grid and args.seed is not None:
        raise ValueError("--seed draws a uniform sample; a grid (--grid, --levels, --package) has no seed")
    levels, problem, out, objective = args.levels, args.problem, args.out, args.objective
    if args.package:
        folder, card = _shipped_folder(problem or cfg.problem)
        problem, objective = card["problem"], objective or card["objective"]
        levels = levels or card["sampling"].get("levels")
        out = out or str(folder)
    cfg = cfg.replace(problem=problem, objective=objective, sampling="grid" if grid else None, n=args.n,
                      seed=args.seed, out=out, levels=None if levels is None else Table(sorted(levels.items())))

    def job() -> int:
        try:
            path = build_dataset(cfg.problem, cfg.out, objective=cfg.objective, sampling=cfg.sampling_spec(),
                                 problem_kwargs=thaw(cfg.problem_kwargs) or {}, progress=not args.no_progress,
                                 jobs=args.jobs)
        except DatasetIncomplete as exc:  # exit status: the number of failed conditions, as qcar bench's runs
            for condition, error, _ in exc.failures:
                print(f"qcar dataset: condition {condition} failed: {error}", file=sys.stderr)
            print(f"qcar dataset: {exc}", file=sys.stderr)
            return min(len(exc.failures), MAX_EXIT_STATUS)
        if args.package:  # the package ships the tables and the card only
            for name in ("rows.jsonl", "spec.json"):
                (pathlib.Path(path) / name).unlink(missing_ok=True)
        d = read_dataset(path)
        print(f"wrote {len(d)} conditions ({d.card['feasible_rows']} with a feasible design) to {path}: "
              f"{', '.join(d.card['files'] + ['card.json'])}")
        return 0

    return run_job(job, "qcar dataset", cfg.out)


def register(sub) -> None:
    """Add the ``dataset`` subcommand to ``qcar``'s subparsers."""
    p = sub.add_parser("dataset", help="reference optima at many conditions (CSV/Parquet + JSON card)",
                       description=__doc__.replace("``", ""), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="TOML file with a [dataset] table (flags override it)")
    p.add_argument("--problem", default=None, help="a problem with conditions, e.g. paper or ride (default ride)")
    p.add_argument("--objective", default=None, help="objective (default: the problem's default)")
    p.add_argument("--n", type=int, default=None, help="uniform sampling: number of conditions (default 256)")
    p.add_argument("--seed", type=int, default=None, help="uniform sampling: seed (default 0)")
    p.add_argument("--grid", action="store_true", help="a full-factorial grid instead of a uniform sample")
    p.add_argument("--levels", type=_levels, default=None,
                   help="grid (implies --grid): NAME=COUNT,... values per continuous condition (default 5 each; "
                        "every choice of a categorical one)")
    p.add_argument("--out", default=None, help="output folder (default results/dataset)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes solving conditions (default 1)")
    p.add_argument("--package", action="store_true", help="rebuild the dataset shipped in the package (a grid)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_dataset)


__all__ = ["cmd_dataset", "register"]
