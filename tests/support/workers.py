"""Functions that the fault tests hand to spawned pool workers, one per track: each runs the track's own item
function, except that the worker of the item named by the environment variable ``QCAR_TEST_VICTIM`` dies (as if
killed or out of memory). A worker unpickles the function by name, so it imports this light module only."""

from __future__ import annotations

import os
import time

#: Environment variable naming the item whose worker dies (set by the test before the pool starts).
VICTIM_ENV = "QCAR_TEST_VICTIM"


def _die_if(key: str) -> None:
    if os.environ.get(VICTIM_ENV) == key:
        os._exit(3)


def single_or_die(run, out_dir):
    """:func:`experiments.tracks.single.execute_run`; the victim is named by its ``stem``."""
    from experiments.tracks.single import execute_run

    _die_if(str(run.stem))
    if run.seed_index == 0:
        # the victim's neighbour waits (no CPU) so that, where runs are still queued, the death is seen first and a
        # fresh worker takes the dead one's place (the results do not depend on it)
        time.sleep(0.5)
    return execute_run(run, out_dir)


def mo_or_die(run, out_dir):
    """:func:`experiments.tracks.mo.execute_mo_run`; the victim is named by its ``stem``."""
    from experiments.tracks.mo import execute_mo_run

    _die_if(str(run.stem))
    return execute_mo_run(run, out_dir)


def row_or_die(item, out_dir=None):
    """:func:`experiments.tracks.dataset.solve_item`; the victim is named ``row-<index>``."""
    from experiments.tracks.dataset import solve_item

    _die_if(f"row-{item[0]}")
    return solve_item(item, out_dir)


def piece_or_die(piece, out_dir=None):
    """:func:`experiments.tracks.amortised.pieces.execute_piece`; the victim is ``<method>-<index>-<part>``."""
    from experiments.tracks.amortised.pieces import execute_piece

    _die_if(f"{piece.method}-{piece.index}-{piece.part}")
    return execute_piece(piece, out_dir)
