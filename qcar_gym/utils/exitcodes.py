"""Exit statuses of the ``qcar`` command (one place, used by :mod:`qcar_gym.cli` and :mod:`experiments.cli`).

sysexits.h codes, so that ``qcar bench``'s own status (the number of failed runs, 0..63) never collides with
them; 130 and 143 follow the shell's ``128 + signal number`` convention.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_USAGE = 64  # EX_USAGE: bad arguments, config or input value (also: a file that is not what it should be)
EXIT_UNAVAILABLE = 69  # EX_UNAVAILABLE: the Dask scheduler cannot be reached or was lost
EXIT_SOFTWARE = 70  # EX_SOFTWARE: an internal step failed after the work was done (e.g. writing the report)
EXIT_IOERR = 74  # EX_IOERR: a local file or folder cannot be read or written
EXIT_TEMPFAIL = 75  # EX_TEMPFAIL: the output folder is locked by another live sweep (try again later)
EXIT_INTERRUPTED = 130  # 128 + SIGINT: Ctrl-C
EXIT_TERMINATED = 143  # 128 + SIGTERM



def io_error_message(exc: OSError) -> str:
    """An ``OSError`` as one line that names the path (``filename``) it concerns."""
    paths = " -> ".join(str(p) for p in (exc.filename, exc.filename2) if p is not None)
    reason = exc.strerror or str(exc)
    return f"{paths}: {reason}" if paths else reason


__all__ = ["EXIT_INTERRUPTED", "EXIT_IOERR", "EXIT_OK", "EXIT_SOFTWARE", "EXIT_TEMPFAIL", "EXIT_TERMINATED",
           "EXIT_UNAVAILABLE", "EXIT_USAGE", "io_error_message"]
