"""pytest plugin: CPU seconds of each test, its subprocesses and pool workers included (``getrusage``).

    PYTHONPATH=experiments/scripts python -m pytest -q -p no:cacheprovider -p cpu_per_test [--cpu-top N] [--cpu-json FILE]

prints the ``N`` (default 15) tests with the most CPU time (self + children, as ``/usr/bin/time`` counts) and the
sum over all tests; ``--cpu-json`` also writes ``[nodeid, self_s, children_s, wall_s]`` rows. Children's time is
counted when they are waited for, so a pool's workers count in the test that shuts the pool down. The rest of a
session's CPU time (collection: importing the test modules, with torch and SB3) is not in any test.
"""

from __future__ import annotations

import json
import resource
import time

import pytest

_ROWS: list[tuple[str, float, float, float]] = []


def _cpu() -> tuple[float, float]:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime


def pytest_addoption(parser):
    parser.addoption("--cpu-top", type=int, default=15, help="tests listed by CPU time (default 15)")
    parser.addoption("--cpu-json", default=None, help="write every test's CPU times to this JSON file")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    a, b, t = *_cpu(), time.perf_counter()
    yield
    a2, b2 = _cpu()
    _ROWS.append((item.nodeid, a2 - a, b2 - b, time.perf_counter() - t))


def pytest_terminal_summary(terminalreporter, config):
    rows = sorted(_ROWS, key=lambda r: -(r[1] + r[2]))
    tr = terminalreporter
    tr.section("CPU time per test (self + children)")
    for nodeid, own, children, _ in rows[: config.getoption("--cpu-top")]:
        tr.write_line(f"{own + children:7.2f} s  {nodeid}" + (f"  (children {children:.2f} s)" if children else ""))
    tr.write_line(f"{sum(r[1] + r[2] for r in rows):7.1f} s  in {len(rows)} tests")
    path = config.getoption("--cpu-json")
    if path:
        with open(path, "w") as f:
            json.dump(rows, f)
