"""Scratch arrays reused from chunk to chunk of one batched evaluation.

A large batch is evaluated in chunks; were every chunk to allocate its multi-megabyte temporaries afresh, the C
library would hand them back to the operating system at each chunk's end and fault them in again at the next
(page faults, zeroed pages: system time). A :class:`Workspace` keeps one flat buffer per name for the whole
call instead: the first chunk allocates it, the next ones write into the same memory.
"""

from __future__ import annotations

import math
import threading

import numpy as np


class Workspace:
    """Named scratch arrays of one call (not shared between threads: make one per call).

    ``keep=False`` makes every :meth:`get` a plain ``np.empty`` (for a call of one chunk: nothing to reuse)."""

    def __init__(self, keep: bool = True) -> None:
        self._buffers: dict[str, np.ndarray] | None = {} if keep else None

    def get(self, name: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
        """An uninitialised C-contiguous array of ``shape`` and ``dtype`` backed by buffer ``name`` (grown when
        too small; its contents are whatever the last user left)."""
        if self._buffers is None:
            return np.empty(shape, dtype=dtype)
        size = math.prod(shape)
        buf = self._buffers.get(name)
        if buf is None or buf.dtype != dtype or buf.size < size:
            buf = self._buffers[name] = np.empty(size, dtype=dtype)
        return buf[:size].reshape(shape)


#: A workspace that keeps nothing (every array fresh).
FRESH = Workspace(keep=False)

_LOCAL = threading.local()


def thread_workspace(name: str) -> Workspace:
    """This thread's workspace ``name``, kept for the life of the thread: an evaluator's buffers are then reused
    from call to call as well as from chunk to chunk (each evaluator keeps a few to a few tens of MB; see
    :func:`release_workspaces`). Only for code that returns no view into its buffers and does not reenter."""
    spaces = getattr(_LOCAL, "spaces", None)
    if spaces is None:
        spaces = _LOCAL.spaces = {}
    ws = spaces.get(name)
    if ws is None:
        ws = spaces[name] = Workspace()
    return ws


def release_workspaces() -> None:
    """Free this thread's kept workspaces (:func:`thread_workspace`); the next calls allocate them again."""
    _LOCAL.spaces = {}


__all__ = ["FRESH", "Workspace", "release_workspaces", "thread_workspace"]
