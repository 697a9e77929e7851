"""Thread count of the BLAS that scipy and numpy load (dense eigen-decompositions)."""
from __future__ import annotations

import ctypes
from contextlib import contextmanager
from functools import lru_cache

__all__ = ["blas_threads"]


@lru_cache(maxsize=1)
def _openblas_handles():
    """(set, get) function pairs of every OpenBLAS loaded in this process (Linux; else [])."""
    out = []
    try:
        with open("/proc/self/maps") as fh:
            paths = {w for line in fh for w in line.split() if "openblas" in w and ".so" in w}
    except OSError:
        return out
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", "", "_64"):
            for pre in ("scipy_openblas", "openblas"):
                s, g = f"{pre}_set_num_threads{suffix}", f"{pre}_get_num_threads{suffix}"
                if hasattr(lib, s) and hasattr(lib, g):
                    out.append((getattr(lib, s), getattr(lib, g)))
    return out


@contextmanager
def blas_threads(n: int = 1):
    """Temporarily limit OpenBLAS to ``n`` threads (dense eigh of a 384 x 384 matrix is ~7x
    faster on one thread than on two shared cores here).  Best effort: a no-op where OpenBLAS
    is not found.

    Parameters
    ----------
    n : int
        Number of BLAS threads inside the ``with`` block; the previous count of every loaded
        OpenBLAS is restored on exit.

    Yields
    ------
    None
        Control to the body of the ``with`` block.
    """
    import scipy.linalg  # noqa: F401  (make sure scipy's OpenBLAS is loaded too)
    hs = _openblas_handles()
    old = [g() for _, g in hs]
    for s_, _ in hs:
        s_(int(n))
    try:
        yield
    finally:
        for (s_, _), o in zip(hs, old):
            s_(int(o))
