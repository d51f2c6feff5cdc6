"""``qcar dataset``: the reference optimum at many conditions, written as CSV/Parquet with a JSON card.

Example: ``qcar dataset --problem ride --n 256 --seed 0 --out DIR`` (seeded uniform conditions) or
``qcar dataset --problem ride --grid --levels m=5,speed=6 --out DIR``; ``--config FILE`` reads a ``[dataset]`` table
(:class:`experiments.config.DatasetConfig`) and the flags override it. Ctrl-C keeps every finished row: rerun the
same command to resume. ``--package`` rebuilds the dataset shipped inside the package (a grid).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from qcar_gym.utils.exitcodes import EXIT_INTERRUPTED

#: Grid levels of the datasets shipped in the package, per problem.
PACKAGE_LEVELS: dict[str, dict[str, int]] = {"paper": {"m": 7}, "ride": {"m": 5, "speed": 6}}


def _levels(text: str) -> dict[str, int]:
    out = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        try:
            out[name.strip()] = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected NAME=COUNT[,NAME=COUNT...], got {text!r}") from None
        if not sep or not name.strip():
            raise argparse.ArgumentTypeError(f"expected NAME=COUNT[,NAME=COUNT...], got {text!r}")
    return out


def cmd_dataset(args: argparse.Namespace) -> int:
    from qcar_gym.problems.datasets import SHIPPED, build_dataset, read_dataset

    from .config import DatasetConfig, Table, load_dataset_config

    cfg = load_dataset_config(args.config) if args.config else DatasetConfig()
    sampling = "grid" if (args.grid or args.package or args.levels is not None) else None
    levels = args.levels
    problem = args.problem
    out = args.out
    if args.package:
        problem = problem or cfg.problem
        levels = levels or PACKAGE_LEVELS[problem]
        out = out or str(pathlib.Path(__file__).resolve().parent.parent / "qcar_gym" / "data" / "datasets"
                         / SHIPPED[problem])
    cfg = cfg.replace(problem=problem, objective=args.objective, sampling=sampling, n=args.n, seed=args.seed,
                      out=out, levels=None if levels is None else Table(sorted(levels.items())))
    from .config import _thaw

    try:
        path = build_dataset(cfg.problem, cfg.out, objective=cfg.objective, sampling=cfg.sampling_spec(),
                             problem_kwargs=_thaw(cfg.problem_kwargs) or {}, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"qcar dataset: interrupted; finished rows are kept in {cfg.out}: rerun the same command to resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.package:  # the package ships the tables and the card only
        for name in ("rows.jsonl", "spec.json"):
            (pathlib.Path(path) / name).unlink(missing_ok=True)
    d = read_dataset(path)
    print(f"wrote {len(d)} conditions ({d.card['feasible_rows']} with a feasible design) to {path}: "
          f"{', '.join(d.card['files'] + ['card.json'])}")
    return 0


def register(sub) -> None:
    """Add the ``dataset`` subcommand to ``qcar``'s subparsers."""
    p = sub.add_parser("dataset", help="reference optima at many conditions (CSV/Parquet + JSON card)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="TOML file with a [dataset] table (flags override it)")
    p.add_argument("--problem", default=None, help="problem with conditions: paper or ride (default ride)")
    p.add_argument("--objective", default=None, help="objective (default: the problem's, mixed / AW_seat)")
    p.add_argument("--n", type=int, default=None, help="uniform sampling: number of conditions (default 256)")
    p.add_argument("--seed", type=int, default=None, help="uniform sampling: seed (default 0)")
    p.add_argument("--grid", action="store_true", help="a full-factorial grid instead of a uniform sample")
    p.add_argument("--levels", type=_levels, default=None, help="grid (implies --grid): NAME=COUNT,... values per continuous condition")
    p.add_argument("--out", default=None, help="output folder (default results/dataset)")
    p.add_argument("--package", action="store_true", help="rebuild the dataset shipped in the package (a grid)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_dataset)
