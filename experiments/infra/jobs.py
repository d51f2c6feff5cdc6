"""How every long job ends, the same for every track: its own status, or one line on stderr and the status of an
interruption (130 / 143), a lost cluster (69), a locked folder (75) or an I/O error (74)."""

from __future__ import annotations

import sys
from typing import Callable

from qcar_gym.utils.exitcodes import EXIT_IOERR, EXIT_TEMPFAIL, EXIT_UNAVAILABLE, io_error_message

from experiments.infra.dask import ClusterUnavailable
from experiments.infra.lock import OutputLocked
from experiments.infra.signals import run_interruptible


def run_job(job: Callable[[], int], what: str, out) -> int:
    """``job()``'s exit status, with the failures every track shares mapped to exit statuses and messages that
    name ``what`` (the command) and ``out`` (where what finished is kept)."""
    try:
        return run_interruptible(job, what, f"what finished is kept in {out}: rerun the same command to resume")
    except ClusterUnavailable as exc:
        print(f"{what}: unreachable cluster: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    except OutputLocked as exc:
        print(f"{what}: {exc}", file=sys.stderr)
        return EXIT_TEMPFAIL
    except OSError as exc:
        if isinstance(exc, ImportError):
            raise
        print(f"{what}: I/O error: {io_error_message(exc)}", file=sys.stderr)
        return EXIT_IOERR


__all__ = ["run_job"]
