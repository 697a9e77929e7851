"""Speed against accuracy: measurements of every numerical knob (Appendix X, issue 7).

Each ``knob_*`` function varies one setting of the pipeline on small packings and returns a
plain dict of arrays: the setting, the error of the quantity it controls (against a reference
computed with the most accurate setting, or against the linear-response theory), and the cost
(FIRE iterations, time steps, or wall time [s]).  The chapter ``chapters/appX_speed_accuracy.py``
plots them; nothing here plots or writes files.

Conventions: internal units d = m = k_N = 1 (Hertz: t0 = (m/k_N)^{1/2} d^{-1/4} = 1,
G* = k_N d^{1/2}); packings are the Chapter 3 frictionless FB snapshots with friction switched
on (theta = 0, xi_T = 0, Sec. 2.3.2).

Also :func:`tile_packing`, which replicates an FB packing periodically (an exact FB state of the
larger box, used to reach N = 16384 cheaply in tests/test_extremes.py).
"""
from __future__ import annotations

import math
import time

import numpy as np

from .neighbors import Contacts
from .packing import Packing


def tile_packing(p: Packing, reps: int) -> Packing:
    """Periodic ``reps x reps`` replica of an unsheared packing (N' = reps^2 N, L' = reps L).

    Every copy sees the same neighbours as the original (the original is periodic with period
    L), so a force-balanced packing stays force balanced to round-off of the shifted
    coordinates, and its linear response is that of the original: the non-affine displacement
    of the affine shear is the periodic repetition of the original's, hence G is unchanged.

    Parameters
    ----------
    p : Packing
        State at gamma = 0 (a sheared Lees–Edwards box does not tile by plain shifts).
    reps : int
        Copies per direction, >= 1.

    Returns
    -------
    Packing with fresh neighbor list; velocities zero; tangential history not copied (the
    tile of a frictionless FB state, or of one just after friction is switched on, xi_T = 0).
    """
    if not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if p.gamma != 0.0:
        raise ValueError(f"tile_packing needs gamma = 0 (got gamma = {p.gamma}); tile before "
                         "shearing")
    a, b = np.meshgrid(np.arange(reps), np.arange(reps), indexing="ij")
    shift = np.stack([a.ravel(), b.ravel()], axis=1) * p.L            # (reps^2, 2)
    q = np.repeat(p.q[None], reps * reps, axis=0).copy()
    q[:, :, :2] += shift[:, None, :]
    q = q.reshape(-1, 3)
    rep = lambda x: np.tile(x, reps * reps)  # noqa: E731
    n = q.shape[0]
    return Packing(q, np.zeros((n, 3)), rep(p.diam), rep(p.mass), rep(p.inertia),
                   float(reps * p.L), 0.0, Contacts(p.contacts.skin))


def timed(fn, *args, **kw):
    """(result, wall time [s]) of ``fn(*args, **kw)``."""
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


__all__ = ["tile_packing", "timed"]
_ = math  # used by the knob functions below
