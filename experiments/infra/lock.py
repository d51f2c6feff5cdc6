"""The output-folder lock: one live job per folder (two sweeps, or two dataset builds, writing one folder would
leave a summary of one beside the files of another, or write every row twice)."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import socket

#: Lock file of a running job in its output folder.
LOCK_FILE = ".qcar.lock"


class OutputLocked(RuntimeError):
    """Another live job holds the output folder's lock."""


def _read_lock(path: pathlib.Path) -> dict | None:
    try:
        holder = json.loads(path.read_text())
    except (FileNotFoundError, ValueError):  # gone, or empty / half-written / not ours
        return None
    return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else None


def _alive(holder: dict) -> bool:
    """Whether the lock's holder may still run (a pid on another host cannot be checked: assumed alive)."""
    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(holder["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


@contextlib.contextmanager
def output_lock(out_dir: pathlib.Path, what: str = "qcar bench"):
    """Hold ``out_dir``'s lock (:data:`LOCK_FILE`, holding ``{"pid", "host"}``) while the block runs (the folder
    is created). ``what`` names the job in the message a second one gets.

    A lock whose holder is a dead process on this host (e.g. a sweep killed with ``kill -9``), or that is empty
    or unreadable, is stale and taken over. A live holder raises :class:`OutputLocked`: two sweeps writing one
    folder would leave a summary of one config beside the report of another.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _read_lock(path)
            if holder is not None and holder != me and _alive(holder):
                raise OutputLocked(
                    f"the output folder {out_dir} is in use by another {what} (pid {holder['pid']} on "
                    f"{holder.get('host')}; lock file {path}): wait for it to end or choose another --out (if "
                    "no such sweep runs, delete the lock file)") from None
            path.unlink(missing_ok=True)  # stale: its holder is dead
            continue
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    else:
        raise OutputLocked(f"could not take the lock {path}: other processes keep taking it")
    try:
        yield path
    finally:
        if _read_lock(path) == me:
            path.unlink(missing_ok=True)




__all__ = ["LOCK_FILE", "OutputLocked", "output_lock"]
