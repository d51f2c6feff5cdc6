"""Runs on a Dask distributed cluster (``qcar bench --scheduler ADDRESS``; the ``dask`` extra)."""

from __future__ import annotations

import contextlib
import os
import pathlib
import sys
from typing import Callable

from qcar_gym.utils.extras import MissingExtraError, missing_extra_message

#: Seconds between the "no workers yet" notices while a Dask scheduler has no workers.
NO_WORKER_NOTICE_S = 30.0


class ClusterUnavailable(RuntimeError):
    """The Dask scheduler cannot be reached or was lost mid-sweep."""


def _scheduler_lost(client) -> bool:
    if client.status != "running":
        return True
    try:
        client.scheduler_info()  # cached; a lost scheduler shows in the status first
        client.run_on_scheduler(os.getpid)
    except Exception:  # noqa: BLE001 - any failure to talk to it
        return True
    return False


def _wait_for_workers(client, scheduler: str) -> None:
    """Wait for the scheduler's first worker, saying so on stderr every :data:`NO_WORKER_NOTICE_S` seconds."""
    waited = 0.0
    while not client.scheduler_info().get("workers"):
        print(f"qcar bench: the Dask scheduler {scheduler} has no workers; waiting for one (start one with "
              f"`dask worker {scheduler}`; waited {waited:.0f} s; Ctrl-C stops)", file=sys.stderr, flush=True)
        try:
            client.wait_for_workers(1, timeout=NO_WORKER_NOTICE_S)
        except TimeoutError:
            waited += NO_WORKER_NOTICE_S
            if client.status != "running":
                raise ClusterUnavailable(f"lost the Dask scheduler {scheduler} while waiting for workers") from None
        else:
            return


def iter_dask(pending: list, out_dir: pathlib.Path, scheduler: str, fn: Callable, on_failure: Callable):
    """Run ``pending`` on the Dask scheduler's workers, yielding ``(item, result)`` as they finish (``fn`` and
    ``on_failure`` as for :func:`experiments.infra.pool.iter_local`); Ctrl-C / SIGTERM cancel what is queued."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_as_completed
    except ImportError:
        raise MissingExtraError(missing_extra_message("distributed", "--scheduler (runs on a Dask cluster)")) from None
    try:
        client = Client(scheduler)
    except (OSError, TimeoutError, ValueError) as exc:  # TimeoutError is an OSError; ValueError: bad address
        raise ClusterUnavailable(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
    with client:
        _wait_for_workers(client, scheduler)
        # an absolute path: the workers' working directories may differ from ours
        futures = {client.submit(fn, run, str(out_dir.resolve()), pure=False): run for run in pending}
        try:
            for fut in dask_as_completed(list(futures)):
                run = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001
                    if _scheduler_lost(client):  # every run in flight is lost with it: not their failure
                        raise ClusterUnavailable(
                            f"lost the Dask scheduler {scheduler!r} mid-sweep ({type(exc).__name__}: {exc}); the "
                            "finished runs are kept: rerun the same command to resume") from None
                    if isinstance(exc, OSError) and getattr(exc, "filename", None):
                        raise  # a worker could not write the run's files: an I/O error of the sweep
                    row = on_failure(run, out_dir, exc, None)  # e.g. its worker died (KilledWorker): record, go on
                yield run, row
        except BaseException:  # Ctrl-C, SIGTERM, lost scheduler: queued runs are dropped at once
            with contextlib.suppress(Exception):
                client.cancel(list(futures), force=True)
            raise




__all__ = ["ClusterUnavailable", "NO_WORKER_NOTICE_S", "iter_dask"]
