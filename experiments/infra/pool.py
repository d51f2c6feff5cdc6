"""The local worker pool of every track: spawned processes, one item at a time each, fed as results come back.

Each worker has its own pipe and runs one item at a time, so a worker that dies (killed, out of memory, segfault)
is exactly its item's failure: that item is recorded as failed, a fresh worker takes its place, and every other
item goes on undisturbed (a process pool breaks as a whole). Workers end themselves when the parent process is
gone (``kill -9`` of the sweep), ignore the terminal's Ctrl-C (the parent decides and ends them), and are started
as items need them.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import pathlib
import threading
import time
import traceback
from concurrent.futures.process import BrokenProcessPool
from typing import Callable

from experiments.infra.signals import signals_deferred

#: Seconds between a pool worker's checks that the sweep's process is still alive.
PARENT_POLL_S = 0.5


def watch_parent(parent_pid: int) -> None:
    """Start a daemon thread that ends this worker process as soon as the sweep's process is gone.

    Without it, a sweep killed with ``kill -9`` leaves its workers running (they finish their run, then wait
    forever for work). The parent's death re-parents the worker, so ``os.getppid()`` changes.
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="qcar-parent-watchdog", daemon=True).start()


def _worker_main(conn, parent_pid: int) -> None:
    """A local worker: receive ``(fn, run, out_dir)``, send back ``("ok", row)`` or ``("raised", exc, tb)``;
    ``None`` ends it."""
    import signal

    watch_parent(parent_pid)
    # Ctrl-C in a terminal reaches the whole process group: the sweep's process alone decides, and ends us.
    # SIGINT was blocked from our first instruction (inherited from _Worker.start); ignore it, then unblock.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, run, out_dir = msg
        try:
            reply = ("ok", fn(run, out_dir))
        except BaseException as exc:  # noqa: BLE001 - reported to the sweep, which decides
            reply = ("raised", exc, traceback.format_exc())
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - e.g. an exception that cannot be pickled
            conn.send(("raised", RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}"), str(exc)))


class _Worker:
    """One spawned worker process and the parent's end of its pipe."""

    def __init__(self, ctx) -> None:
        self.conn, self._child = ctx.Pipe()
        # spawn: workers start clean (no inherited torch/OpenMP state); they import the packages themselves.
        self.proc = ctx.Process(target=_worker_main, args=(self._child, os.getpid()), name="qcar-bench-worker")
        self.run = None  # the item it is running

    def start(self) -> None:
        """Start the process with SIGINT blocked, so that a Ctrl-C while it imports does not kill it half-way
        (it ignores SIGINT once running). Here a Ctrl-C or SIGTERM waits for the start to complete
        (:func:`~experiments.infra.signals.signals_deferred`): cut short between the spawn and the write of its
        start-up data, the worker would read a truncated pipe and print a traceback."""
        import signal

        blocking = hasattr(signal, "pthread_sigmask")
        with signals_deferred(signal.SIGINT, signal.SIGTERM):
            if blocking:
                # multiprocessing's resource tracker starts with the first spawned process, and its start ends by
                # unblocking SIGINT in this thread: started first, it cannot undo the block below
                from multiprocessing import resource_tracker

                resource_tracker.ensure_running()
                old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                self.proc.start()
            finally:
                if blocking:
                    signal.pthread_sigmask(signal.SIG_SETMASK, old)
                self._child.close()

    def submit(self, run, out_dir: pathlib.Path, fn: Callable) -> None:
        self.conn.send((fn, run, out_dir))  # fn is pickled by name: a module-level function
        self.run = run

    def stop(self, timeout: float) -> None:
        with contextlib.suppress(Exception):
            self.conn.send(None)
        if self.proc.pid is not None:  # started
            self.proc.join(timeout)
            if self.proc.is_alive():
                self.proc.terminate()
                self.proc.join(10)
        self.conn.close()


def iter_local(pending: list, out_dir: pathlib.Path, jobs: int, fn: Callable, on_failure: Callable, feed=None):
    """Run ``pending`` on ``jobs`` spawned worker processes, yielding ``(run, row)`` as they finish.

    ``fn(item, out_dir)`` runs one item (a module-level function, pickled by name, that records its own failures
    instead of raising) and ``on_failure(item, out_dir, exc, tb)`` gives the result of an item whose worker died
    or raised.
    ``feed()``, when given, is called whenever the queue has run dry (at the start, and after the consumer has
    seen each result) and returns more items (possibly none): work that depends on earlier results runs
    on the same workers (the amortised track, :mod:`experiments.tracks.amortised`, feeds its stages this way). The
    iteration ends when no item is running and neither the queue nor ``feed`` has any.

    Each worker has its own pipe and runs one run at a time, so a worker that dies (killed, out of memory,
    segfault) is exactly its run's failure: that run is recorded as failed, a fresh worker takes its place, and
    every other run goes on undisturbed (a process pool breaks as a whole and leaves the crash to be found by
    rerunning suspects). Workers start as items need them, at most ``jobs``. On Ctrl-C / SIGTERM / close, the
    queued runs are dropped and the running ones ended at once; their files are written atomically, so an ended
    run leaves at most a temporary file.
    """
    queue = list(pending)

    def more(feeding: bool) -> bool:
        if not queue and feeding and feed is not None:
            queue.extend(feed())
        return bool(queue)

    if jobs == 1:
        while more(True):
            run = queue.pop(0)
            yield run, fn(run, out_dir)
        return
    ctx = multiprocessing.get_context("spawn")
    workers: list[_Worker] = []
    clean_end = False

    def dispatch(feeding: bool) -> None:
        """Give queued items to free workers, starting workers (up to ``jobs``) as needed."""
        while more(feeding):
            w = next((w for w in workers if w.run is None), None)
            if w is None:
                if len(workers) >= jobs:
                    return
                w = _Worker(ctx)
                workers.append(w)  # listed before it starts: an interrupt in start() still stops it
                w.start()
            w.submit(queue.pop(0), out_dir, fn)

    try:
        dispatch(True)
        while any(w.run is not None for w in workers):
            busy = [w for w in workers if w.run is not None]
            ready = set(multiprocessing.connection.wait([x for w in busy for x in (w.conn, w.proc.sentinel)]))
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                run, w.run = w.run, None
                reply = None
                if w.conn in ready:
                    with contextlib.suppress(EOFError, OSError):
                        reply = w.conn.recv()
                if reply is None:  # the process died without answering: a fresh worker takes its place
                    w.proc.join(10)
                    row = on_failure(run, out_dir, BrokenProcessPool(
                        f"the worker process running this run died (exit code {w.proc.exitcode})"), None)
                    workers.remove(w)
                    w.stop(0)
                elif reply[0] == "ok":
                    row = reply[1]
                else:
                    exc, tb = reply[1], reply[2]
                    if isinstance(exc, OSError):  # the worker could not write the run's files: I/O error
                        raise exc
                    row = on_failure(run, out_dir, exc, tb)
                dispatch(False)  # keep the workers busy while the consumer looks at the result
                yield run, row
                dispatch(True)  # what the consumer's decisions added
        clean_end = True
    finally:
        for w in workers:
            w.stop(10 if clean_end else 0)




__all__ = ["PARENT_POLL_S", "iter_local", "watch_parent"]
