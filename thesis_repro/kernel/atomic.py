"""Atomic file writes: every file the package writes goes through this module.

A file is written to a temporary file in the destination's folder (same filesystem), flushed,
fsync'ed and moved into place with ``os.replace``.  A reader therefore sees either the old file
or the complete new one, never a half-written file, and a writer killed at any moment leaves at
most a stray temporary file named ``.tmp-<name>.*`` beside the destination (removed by
:meth:`thesis_repro.store.records.Store.clean` inside a store).

* :func:`write_bytes` / :func:`write_text` for data held in memory;
* :func:`replacing` for files written by a library that wants a path (matplotlib ``savefig``,
  ``nbformat.write``, ``hoomd.open``): it yields the temporary path and moves it into place when
  the block ends without an exception;
* :func:`save_arrays` / :func:`load_arrays`: a dict of arrays as one ``.npz`` file (numpy
  ``savez``; read back with ``allow_pickle=False``), the checkpoint format;
* :func:`move`: move a finished file into place (same filesystem: atomic).
"""
from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["write_bytes", "write_text", "replacing", "save_arrays", "load_arrays", "move"]


def _fsync_path(path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


@contextlib.contextmanager
def replacing(path, *, fsync: bool = True):
    """Context manager: a temporary path beside ``path`` that replaces ``path`` at the end.

    The temporary name keeps the suffix of ``path`` (libraries choose the format by it).  On an
    exception in the block the temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : path-like
        Destination; its folder is created if missing.
    fsync : bool
        Flush the file to disk before the move (default True; progress files skip it).

    Yields
    ------
    pathlib.Path
        The temporary file to write.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        if fsync:
            _fsync_path(tmp)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_bytes(path, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (module docstring).

    Parameters
    ----------
    path : path-like
        Destination; its folder is created if missing.
    data : bytes
        The content.
    fsync : bool
        Flush the file to disk before the move.

    Returns
    -------
    pathlib.Path
        The destination.
    """
    path = Path(path)
    with replacing(path, fsync=False) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
    return path


def write_text(path, text: str, *, fsync: bool = True) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically.

    Parameters
    ----------
    path : path-like
        Destination; its folder is created if missing.
    text : str
        The content.
    fsync : bool
        Flush the file to disk before the move.

    Returns
    -------
    pathlib.Path
        The destination.
    """
    return write_bytes(path, text.encode("utf-8"), fsync=fsync)


def save_arrays(path, arrays: dict) -> Path:
    """Write a dict of arrays as one ``.npz`` file atomically (numpy ``savez``, no pickles).

    Parameters
    ----------
    path : path-like
        Destination.
    arrays : dict
        ``{name: array}``; object arrays are not allowed (they would need pickles to read).

    Returns
    -------
    pathlib.Path
        The destination.
    """
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def load_arrays(path) -> dict:
    """Arrays of an ``.npz`` file written by :func:`save_arrays` (``allow_pickle=False``).

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    dict
        ``{name: ndarray}``, read into memory.
    """
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def move(src, dst) -> Path:
    """Move the finished file ``src`` to ``dst`` (``os.replace``: atomic on one filesystem).

    Parameters
    ----------
    src : path-like
        The finished file.
    dst : path-like
        Destination; its folder is created if missing.

    Returns
    -------
    pathlib.Path
        The destination.
    """
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    os.replace(src, dst)
    return dst
