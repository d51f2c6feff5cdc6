"""A run's files: its record (``.json``: fingerprint, definition, result row, traceback) and its trace (``.npz``
arrays), written atomically -- the trace first, the record last -- and read back with damage detection.

A run counts as finished when its record is readable, has the run's fingerprint and no error, and its trace loads
with every required array of ``nfev`` rows. A damaged file (empty, truncated, not JSON or not an ``.npz``, missing
keys or columns, wrong shapes) is reported by :func:`damage` so that the sweep runs the run again; a folder in a
file's place is an I/O error (:class:`IsADirectoryError`), not damage.
"""

from __future__ import annotations

import errno
import io
import json
import pathlib
import zipfile

import numpy as np

from qcar_gym.utils.fileio import atomic_write_bytes, atomic_write_text


def read_record(path: str | pathlib.Path, columns=()) -> dict | None:
    """A run's record, or ``None`` when the file does not exist.

    Raises ``ValueError`` naming the file when it is not UTF-8 JSON, not a run record (an object with a
    ``"fingerprint"`` string and a ``"row"`` object) or its row lacks one of ``columns``; ``OSError`` when it
    cannot be read (a folder in its place, no permission).
    """
    path = pathlib.Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    try:
        rec = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"run file {path} is not JSON text: {exc}") from None
    if not (isinstance(rec, dict) and isinstance(rec.get("fingerprint"), str) and isinstance(rec.get("row"), dict)):
        shown = repr(rec) if len(repr(rec)) < 80 else repr(rec)[:77] + "..."
        raise ValueError(f"run file {path} is not a run record (a JSON object with 'fingerprint' and 'row'), "
                         f"got {shown}")
    missing = [c for c in columns if c not in rec["row"]]
    if missing:
        raise ValueError(f"run file {path}: its 'row' lacks the column(s) {missing}")
    return rec


def read_trace(path: str | pathlib.Path, keys, nfev: int | None = None, *, optional=(), rows_of: str | None = None
               ) -> dict[str, np.ndarray]:
    """A run's trace: the arrays ``keys`` (and ``optional`` ones when present), all with the same number of rows
    (``nfev``, when given; ``rows_of`` names the array that sets it, default the first key).

    Raises ``ValueError`` naming the file when it is missing, not an ``.npz`` archive (empty, truncated, other
    data), lacks a key, or its arrays disagree in rows; ``PermissionError`` when it cannot be opened.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"run trace {path} is missing")
    try:
        z = np.load(path, allow_pickle=False)
        try:
            files = getattr(z, "files", None)
            if files is None:
                raise ValueError("not an .npz archive of arrays")
            missing = [k for k in keys if k not in files]
            if missing:
                raise ValueError(f"it lacks the array(s) {missing}")
            tr = {k: z[k] for k in (*keys, *(k for k in optional if k in files))}
        finally:
            if hasattr(z, "close"):
                z.close()
    except PermissionError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"run trace {path} cannot be read: {exc or type(exc).__name__}") from None
    ref = tr[rows_of or keys[0]]
    n = ref.shape[0] if ref.ndim >= 1 else -1
    if nfev is not None and n != nfev:
        raise ValueError(f"run trace {path} holds {n} evaluations, its run record says nfev={nfev}")
    bad = {k: v.shape for k, v in tr.items() if v.ndim == 0 or v.shape[0] != n}
    if bad:
        raise ValueError(f"run trace {path} has inconsistent shapes {bad} (expected {n} rows each)")
    return tr


def write_run_files(json_path: pathlib.Path, npz_path: pathlib.Path | None, record: dict,
                    arrays: dict[str, np.ndarray] | None) -> None:
    """The trace (when given: ``arrays`` saved compressed) then the record, each atomically."""
    if arrays is not None and npz_path is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(npz_path, buf.getvalue())
    atomic_write_text(json_path, json.dumps(record, indent=1) + "\n")


def damage(json_path: pathlib.Path, npz_path: pathlib.Path | None, fingerprint: str, columns, keys,
           *, optional=()) -> str | None:
    """Why a run's saved files cannot be used (a damaged record or trace), or ``None`` when they are fine or
    simply absent, failed or of another definition. A folder where a file should be raises
    :class:`IsADirectoryError` naming it."""
    for p in (json_path, npz_path):
        if p is not None and p.exists() and not p.is_file():
            raise IsADirectoryError(errno.EISDIR, "a folder is where a run's file should be", str(p))
    try:
        rec = read_record(json_path, columns)
    except ValueError as exc:
        return str(exc)
    if rec is None or rec["fingerprint"] != fingerprint or rec["row"].get("error") is not None or npz_path is None:
        return None
    try:
        read_trace(npz_path, keys, nfev=rec["row"].get("nfev"), optional=optional)
    except ValueError as exc:
        return str(exc)
    return None


def finished_row(json_path: pathlib.Path, npz_path: pathlib.Path | None, fingerprint: str, columns, keys,
                 *, optional=()) -> dict | None:
    """The result row of a finished run (readable record of this fingerprint without error, readable trace), or
    ``None``."""
    if damage(json_path, npz_path, fingerprint, columns, keys, optional=optional) is not None:
        return None
    rec = read_record(json_path, columns)
    if rec is None or rec["fingerprint"] != fingerprint or rec["row"].get("error") is not None:
        return None
    if npz_path is not None and not npz_path.is_file():
        return None
    return rec["row"]


__all__ = ["damage", "finished_row", "read_record", "read_trace", "write_run_files"]
