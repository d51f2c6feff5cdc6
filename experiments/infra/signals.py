"""Interruptions of a long job, the same for every track: Ctrl-C (SIGINT) exits 130 and SIGTERM exits 143, each
with one line on stderr saying that what finished is kept (no traceback); queued work is dropped and running
workers are ended by the pool's own clean-up (``finally`` blocks) on the way out."""

from __future__ import annotations

import contextlib
import signal
import sys
from typing import Callable

from qcar_gym.utils.exitcodes import EXIT_INTERRUPTED, EXIT_TERMINATED


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds exactly like Ctrl-C (a KeyboardInterrupt)."""


def _raise_terminated(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the clean-up short
    raise Terminated()


@contextlib.contextmanager
def sigterm_as_interrupt():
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


def run_interruptible(job: Callable[[], int], what: str, kept: str) -> int:
    """``job()``'s exit status, or 130 (Ctrl-C) / 143 (SIGTERM) with the message ``"<what>: interrupted; <kept>"``
    on stderr; ``kept`` says where what finished is and how to resume."""
    try:
        with sigterm_as_interrupt():
            return job()
    except KeyboardInterrupt as exc:
        how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        print(f"{what}: {how}; {kept}", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


__all__ = ["Terminated", "run_interruptible", "sigterm_as_interrupt"]
