"""Interruptions of a long job, the same for every track: Ctrl-C (SIGINT) exits 130 and SIGTERM exits 143, each
with one line on stderr saying that what finished is kept (no traceback); queued work is dropped and running
workers are ended by the pool's own clean-up (``finally`` blocks) on the way out."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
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


@contextlib.contextmanager
def signals_deferred(*signums: int):
    """While the block runs, the Python handlers of ``signums`` wait: a signal that arrives inside it is handed to
    the handler that was in place (``Terminated``, ``KeyboardInterrupt``, the default action) when the block ends.
    For a step that must not be cut short half-way, such as a worker's start between its spawn and the write of its
    start-up data. (Python runs signal handlers in the main thread only; elsewhere the block runs as it is.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if pending:
            handler = previous[pending[0]]
            if callable(handler):
                handler(pending[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(pending[0])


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


__all__ = ["Terminated", "run_interruptible", "sigterm_as_interrupt", "signals_deferred"]
