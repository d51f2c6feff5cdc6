"""Evaluator throughput and cold reference solves, each in a fresh process, the baseline tree beside this one.

    python experiments/scripts/bench_speed.py [--base PATH] [--batches 1,10,1000,10000,100000] [--million]
                                              [--repeat 3] [--only step,bump,iso,ride,refs]

Every figure is measured in a fresh child interpreter (so the heap state of earlier measurements does not
flatter it) with one BLAS thread, by CPU time (``resource.getrusage``: user and system separately), best of
``--repeat`` runs, the baseline's and this tree's runs interleaved. ``--base PATH`` is a checkout of the code
to compare against (e.g. ``git worktree add /tmp/base 4abb681``, or ``git archive 4abb681 | tar -x -C
/tmp/base``); without it only this tree is measured.

For each evaluator (``step``: ``make_problem("paper").evaluate``; ``bump``, ``iso``: the paper problem on the
half-sine bump and on the ISO 8608 C road at 20 m/s, seed 1; ``ride``: ``make_problem("ride").evaluate``) and
batch size it prints designs per CPU-second of the problem call and of its metric kernel alone
(``step_metrics``, ``road_metrics``, ``unit_variances`` + ``scaled_metrics``), the share of system time, page
faults per design and the child's peak RSS (``ru_maxrss``, the whole process); beside ``step`` the floor of a
batched ``np.linalg.eigvals`` of as many 8x8 state matrices (the same child, after the evaluator). Batches of
one million designs with ``--million``. Then the cold reference solves: ``reference("mixed")`` (the ideal point
and ``J_mixed``) of the paper problem at m = 80 kg, on the bump and on the ISO road, and the ride problem's
constrained ``AW_seat`` optimum at m = 72.5 kg, road C, 22.5 m/s (a condition off the shipped dataset): CPU
seconds of the call in a fresh process.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve()
ROOT = HERE.parents[2]
THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
ROADS = {"step": {}, "bump": {"road": "bump"},
         "iso": {"road": "iso8608", "road_kwargs": {"road_class": "C", "speed": 20.0, "seed": 1}}}


def _step_kernel(prob):
    from qcar_gym.metrics.step import step_metrics

    return lambda x: step_metrics(prob.params, x)


def _road_kernel(prob):
    from qcar_gym.metrics.road import road_metrics

    p = prob.params
    z = prob.road.profile(p.t, p.h)
    return lambda x: road_metrics(p, x, z)


def _stationary_kernel(prob):
    from qcar_gym.metrics.stationary import scaled_metrics, unit_variances

    p, q = prob.params, prob.scenario.q
    return lambda x: scaled_metrics(p, unit_variances(p, x), q)


#: evaluator label -> (problem, its keywords, the metric kernel the problem's evaluate calls)
EVALUATORS = {"step": ("paper", ROADS["step"], _step_kernel), "bump": ("paper", ROADS["bump"], _road_kernel),
              "iso": ("paper", ROADS["iso"], _road_kernel), "ride": ("ride", {}, _stationary_kernel)}
REFERENCES = {
    "paper m=80 mixed": ("paper", {"m": 80.0}, "mixed"),  # a shipped dataset mass: the ideal point is shipped
    "paper m=77 mixed": ("paper", {"m": 77.0}, "mixed"),  # off the dataset: cold
    "bump mixed": ("paper", ROADS["bump"], "mixed"),
    "ISO C 20 m/s mixed": ("paper", ROADS["iso"], "mixed"),
    "ride m=72.5 C 22.5 AW_seat": ("ride", {"m": 72.5, "road_class": "C", "speed": 22.5}, "AW_seat"),
}


# --- child side ---------------------------------------------------------------------------------------------
def _usage():
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime, r.ru_minflt, r.ru_maxrss


def _calls(n: int) -> int:
    """Calls per measurement: enough designs for a stable figure, one call from 10 000 designs up."""
    return max(1, min(2000, 20_000 // n))


def child_throughput(what: str, n: int, kernel: bool) -> dict:
    import numpy as np

    import qcar_gym

    problem, kw, kernel_of = EVALUATORS[what]
    prob = qcar_gym.make_problem(problem, **kw)
    lo, hi = prob.bounds.T
    calls = _calls(n)
    pool = n * calls  # distinct designs for every call: the problems keep their last batch (a repeat is a memo hit)
    X = lo + np.random.default_rng(0).random((pool, 4)) * (hi - lo)
    fn = kernel_of(prob) if kernel else prob.evaluate
    fn(X[:2])  # imports, the problem's ideal point, caches of the road: not part of the figure
    batches = [X[(i * n) % pool: (i * n) % pool + n] for i in range(calls)]
    u0, s0, f0, _ = _usage()
    for b in batches:
        fn(b)
    u1, s1, f1, rss = _usage()
    out = {"designs": n * calls, "user": u1 - u0, "sys": s1 - s0, "minflt": f1 - f0, "maxrss_kb": rss}
    if what == "step" and not kernel:  # the eigvals floor: as many 8x8 state matrices, batched like the call
        from qcar_gym.model.state_space import state_space

        if n <= 10_000:  # batched like the calls
            A = [state_space(prob.params, b)[0] for b in batches]
        else:  # the first 10 000 designs' matrices, as many times as the batch has (64 MB per 10^5 matrices)
            A = [state_space(prob.params, X[:10_000])[0]] * (n // 10_000)
        u0, s0, _, _ = _usage()
        for a in A:
            np.linalg.eigvals(a)
        u1, s1, _, _ = _usage()
        out["eig_cpu"] = (u1 - u0) + (s1 - s0)
    return out


def child_reference(name: str) -> dict:
    import qcar_gym

    problem, kw, key = REFERENCES[name]
    u0, s0, _, _ = _usage()
    prob = qcar_gym.make_problem(problem, **kw)
    res = prob.reference(key)
    u1, s1, _, rss = _usage()
    return {"user": u1 - u0, "sys": s1 - s0, "maxrss_kb": rss, "fun": res.fun, "x": [float(v) for v in res.x]}


# --- parent side --------------------------------------------------------------------------------------------
def run_child(tree: pathlib.Path, args: list[str]) -> dict:
    env = dict(os.environ)
    env.update({v: "1" for v in THREADS})
    env["PYTHONPATH"] = str(tree)
    out = subprocess.run([sys.executable, str(HERE), "--child", *args], env=env, cwd=str(tree), check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def best(trees: dict, args: list[str], repeat: int) -> dict:
    """Best (least CPU) of ``repeat`` fresh-process runs per tree, the trees interleaved."""
    results: dict[str, dict] = {}
    for _ in range(repeat):
        for label, tree in trees.items():
            r = run_child(tree, args)
            cpu = r["user"] + r["sys"]
            if label not in results or cpu < results[label]["user"] + results[label]["sys"]:
                results[label] = r
    return results


def _fmt(r: dict) -> str:
    cpu = r["user"] + r["sys"]
    return (f"{r['designs'] / cpu:10.0f}/s sys {100 * r['sys'] / cpu:3.0f}% flt {r['minflt'] / r['designs']:6.2f} "
            f"rss {r['maxrss_kb'] / 1024:5.0f}MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=pathlib.Path, help="checkout of the baseline code (e.g. commit 4abb681)")
    ap.add_argument("--batches", default="1,10,1000,10000,100000")
    ap.add_argument("--million", action="store_true", help="also batches of 1 000 000 designs")
    ap.add_argument("--repeat", type=int, default=3, help="fresh-process runs per figure, best taken (3)")
    ap.add_argument("--only", default="step,bump,iso,ride,refs", help="what to measure (comma-separated)")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == "throughput":
            what, n, kernel = rest[0], int(rest[1]), rest[2] == "kernel"
            print(json.dumps(child_throughput(what, n, kernel)))
        else:
            print(json.dumps(child_reference(rest[0])))
        return

    trees = {"base": args.base.resolve()} if args.base else {}
    trees["this"] = ROOT
    batches = [int(b) for b in args.batches.split(",")] + ([1_000_000] if args.million else [])
    only = set(args.only.split(","))
    print(f"trees: {', '.join(f'{k}={v}' for k, v in trees.items())}; one BLAS thread; CPU time, best of "
          f"{args.repeat} fresh processes; designs per CPU-second, system share, minor page faults per design, peak RSS")
    for what in [w for w in EVALUATORS if w in only]:
        for n in batches:
            for level in ("problem", "kernel"):
                res = best(trees, ["throughput", what, str(n), level], args.repeat)
                cells = [f"{label}: {_fmt(r)}" for label, r in res.items()]
                line = f"{what:5s} {level:7s} n={n:>7d}  " + " | ".join(cells)
                if "base" in res:
                    b, t = res["base"], res["this"]
                    speedup = (b["user"] + b["sys"]) / b["designs"] / ((t["user"] + t["sys"]) / t["designs"])
                    line += f" | x{speedup:.2f}"
                if "eig_cpu" in res["this"]:
                    e = res["this"]
                    line += f" | eigvals floor {e['designs'] / e['eig_cpu']:.0f}/s"
                print(line, flush=True)
    if "refs" in only:
        for name in REFERENCES:
            res = best(trees, ["reference", name], args.repeat)
            cells = [f"{label}: {r['user'] + r['sys']:6.2f} CPU-s (sys {r['sys']:.2f}, "
                     f"rss {r['maxrss_kb'] / 1024:.0f}MB)" for label, r in res.items()]
            line = f"reference {name:28s} " + " | ".join(cells)
            if "base" in res:
                b, t = res["base"], res["this"]
                line += f" | x{(b['user'] + b['sys']) / (t['user'] + t['sys']):.2f}"
                rel = abs(t["fun"] / b["fun"] - 1.0)
                line += (" | same answer" if b["x"] == t["x"] and b["fun"] == t["fun"] else
                         f" | optimum {t['fun']!r}, {rel:.1e} from the base's" if rel <= 1e-9 else
                         f" | ANSWER DIFFERS ({b['fun']!r} vs {t['fun']!r})")
            print(line, flush=True)


if __name__ == "__main__":
    main()
