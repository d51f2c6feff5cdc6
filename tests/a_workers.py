"""Functions that the runner tests hand to spawned pool workers.

A worker unpickles the function it runs by name, so it imports this module: it imports only the runner (a test
module would bring pytest, the CLI and the report with it into every worker).
"""

from __future__ import annotations

import os
import time

from experiments import runner

#: The run whose worker dies in test_experiments.py::test_a_dead_worker_fails_only_its_own_run (and its slow
#: variant test_a_dead_workers_place_is_taken_by_a_fresh_one).
VICTIM = ("mixed", "random", 0)


def execute_or_die(run, out_dir):
    """A run whose worker process dies (as if killed or out of memory) for the :data:`VICTIM` run, the real run
    otherwise."""
    if (run.problem.objective, run.optimizer.name, run.seed_index) == VICTIM:
        os._exit(3)
    if run.seed_index == 0:
        # the victim's neighbour in the first pair of runs waits (no CPU) so that, where runs are still queued
        # (the slow variant), the death is seen first and a fresh worker takes the dead one's place (the results
        # do not depend on it)
        time.sleep(0.5)
    return runner.execute_run(run, out_dir)
