"""Compare the per-test CPU files of two suite runs (``--cpu-json`` of :mod:`cpu_per_test`) on a machine whose
speed drifts between runs.

    python experiments/scripts/cpu_compare.py BASE.json RUN.json [RUN2.json ...] [--calibrate FILE ...]

The machine's speed in each run is estimated from tests present in every file: the ratio of their summed CPU time
to BASE's (``--calibrate``: only the tests of these test files, e.g. files the change does not touch; default:
every common test). Each run's total is printed as measured and divided by that factor (BASE's speed), with the
tests that changed most after the same normalisation. Runs of one tree on one machine, minutes apart, differed by up
to 1.4x here; the normalised totals of the same tree agree far better (see the README's test section).
"""

from __future__ import annotations

import argparse
import json


def _load(path: str) -> dict[str, float]:
    return {row[0]: row[1] + row[2] for row in json.load(open(path))}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--calibrate", nargs="*", default=None, help="test files whose tests set the speed factor")
    ap.add_argument("--top", type=int, default=10, help="tests listed by normalised change (default 10)")
    args = ap.parse_args(argv)
    base = _load(args.base)
    runs = {p: _load(p) for p in args.runs}
    common = [k for k in base if all(k in r for r in runs.values())]
    if args.calibrate is not None:
        common = [k for k in common if k.split("::")[0] in set(args.calibrate)]
    if not common:
        raise SystemExit("no test is in every file (and in the --calibrate files): nothing to calibrate on")
    ref = sum(base[k] for k in common)
    print(f"{len(common)} calibration tests, {ref:.1f} CPU-s in {args.base} ({sum(base.values()):.1f} CPU-s in all "
          "its tests)")
    for path, run in runs.items():
        factor = sum(run[k] for k in common) / ref
        print(f"{path}: tests {sum(run.values()):.1f} CPU-s, machine factor {factor:.3f} -> "
              f"{sum(run.values()) / factor:.1f} CPU-s at the base run's speed")
        changes = sorted(((run.get(k, 0.0) / factor - base.get(k, 0.0)), k) for k in set(base) | set(run))
        shown = changes[: args.top] + [c for c in changes[-args.top:] if c[0] > 0]
        for d, k in shown:
            print(f"   {d:+6.2f}  {base.get(k, 0.0):5.2f} -> {run.get(k, 0.0) / factor:5.2f}  {k}")


if __name__ == "__main__":
    main()
