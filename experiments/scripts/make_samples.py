"""Regenerate the committed sample outputs under ``docs/samples/`` (and, with ``--fronts``, the shipped fronts).

A maintainer's command, run from a checkout after a change that alters what a sample shows::

    python experiments/scripts/make_samples.py                      # every sample (hours: the full benchmarks)
    python experiments/scripts/make_samples.py --only paper,ride,mo  # some of them
    python experiments/scripts/make_samples.py --list                # what each sample runs
    python experiments/scripts/make_samples.py --fronts --only none  # only qcar_gym/data/fronts.json

Each sample's command runs into a scratch folder (never into the repository); when it succeeds, the folder's
reports, figures, tables, configs and records (everything but per-run traces, checkpoints and the lock) replace
``docs/samples/<name>``. A failing command leaves the committed sample as it was and the script exits 1 at the end.
The examples in the docs write to scratch folders of their own, so only this script writes ``docs/samples``.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "docs" / "samples"
CONFIGS = ROOT / "experiments" / "configs"

#: name -> qcar arguments; ``{out}`` is the scratch folder.
COMMANDS: dict[str, list[str]] = {
    "paper": ["reproduce", "--out", "{out}"],
    "ride": ["ride", "--out", "{out}"],
    "robust": ["robust", "--out", "{out}", "--no-progress"],
    "bench": ["bench", "--config", str(CONFIGS / "default.toml"), "--out", "{out}", "--no-progress"],
    "bench-peers": ["bench", "--config", str(CONFIGS / "peers.toml"), "--out", "{out}", "--no-progress"],
    "mo": ["bench", "--config", str(CONFIGS / "mo.toml"), "--out", "{out}", "--no-progress"],
    "mo-ride": ["bench", "--config", str(CONFIGS / "mo-ride.toml"), "--out", "{out}", "--no-progress"],
    "amortised": ["bench", "--config", str(CONFIGS / "amortised.toml"), "--out", "{out}", "--no-progress"],
    "control": ["bench", "--config", str(CONFIGS / "control.toml"), "--budget", "4000", "--out", "{out}",
                "--no-progress"],
}
#: Not copied into a sample: per-run traces and checkpoints (large, and rebuilt by rerunning) and the lock.
SKIP_DIRS = {"runs", "checkpoints"}
SKIP_SUFFIXES = {".npz", ".zip", ".pt", ".lock", ".tmp"}


def kept(path: pathlib.Path, root: pathlib.Path) -> bool:
    """Whether a file of a finished output folder belongs in the committed sample."""
    rel = path.relative_to(root)
    return not (set(rel.parts[:-1]) & SKIP_DIRS) and path.suffix not in SKIP_SUFFIXES and path.name != ".qcar.lock"


def make_sample(name: str, jobs: int | None) -> bool:
    """Run one sample's command in a scratch folder; on success replace ``docs/samples/<name>``."""
    with tempfile.TemporaryDirectory(prefix=f"qcar-sample-{name}-") as scratch:
        out = pathlib.Path(scratch) / name
        args = [a.replace("{out}", str(out)) for a in COMMANDS[name]]
        if args[0] == "bench" and jobs is not None:
            args += ["--jobs", str(jobs)]
        cmd = [sys.executable, "-m", "qcar_gym.cli", *args]
        print(f"[{name}] {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        status = subprocess.run(cmd, cwd=ROOT).returncode
        if status != 0:
            print(f"[{name}] failed (exit {status}); docs/samples/{name} left as it was", flush=True)
            return False
        target = SAMPLES / name
        shutil.rmtree(target, ignore_errors=True)
        files = [p for p in sorted(out.rglob("*")) if p.is_file() and kept(p, out)]
        for p in files:
            dest = target / p.relative_to(out)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, dest)
        print(f"[{name}] {len(files)} files -> {target.relative_to(ROOT)} ({time.perf_counter() - t0:.0f} s)",
              flush=True)
        return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default=None, metavar="A,B",
                        help=f"samples to regenerate (default all: {','.join(COMMANDS)}; 'none' for none)")
    parser.add_argument("--fronts", action="store_true",
                        help="first recompute the shipped Pareto fronts (qcar_gym/data/fronts.json)")
    parser.add_argument("--jobs", type=int, default=None, help="--jobs of the qcar bench samples")
    parser.add_argument("--list", action="store_true", help="print each sample's command and exit")
    args = parser.parse_args(argv)
    if args.list:
        for name, cmd in COMMANDS.items():
            print(f"{name:12s} qcar {' '.join(cmd)}")
        return 0
    names = list(COMMANDS) if args.only is None else [n for n in args.only.split(",") if n and n != "none"]
    unknown = sorted(set(names) - set(COMMANDS))
    if unknown:
        parser.error(f"--only: unknown samples {unknown}; allowed: {list(COMMANDS)} or 'none'")
    if args.fronts:
        from qcar_gym.problems.fronts import write_front_cache

        print(write_front_cache(progress=lambda line: print(f"[fronts] {line}", flush=True)))
    failed = [n for n in names if not make_sample(n, args.jobs)]
    if failed:
        print(f"failed: {failed}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
