"""Rattlers by iterated removal (App. D.1).

A grain is a rattler when its coordination number is Z_i <= Z_Th.  After the first pass the
rattlers are removed, the coordination numbers of the rest recounted without them, and the pass
repeated until no new rattler appears (App. D.1; the thesis uses Z_Th = 2 for frictional grains,
since the isostatic coordination of frictional disks is 3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from thesis_repro.kernel.geometry import pair_separation
from thesis_repro.kernel.guards import check_packing


def touching_pairs(packing) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i < j) whose minimum-image distance is below (d_i + d_j)/2, i.e. xi_N > 0.

    Parameters
    ----------
    packing : Packing
        State to scan (its neighbor list is brought up to date).

    Returns
    -------
    pi, pj : int64 ndarrays
        Indices of the touching pairs.
    """
    check_packing(packing)          # a NaN grain would silently have no contacts
    packing.ensure_contacts()
    c = packing.contacts
    pi, pj = np.asarray(c.pi), np.asarray(c.pj)
    if pi.size == 0:
        return pi, pj
    rx, ry, _ = pair_separation(packing.q, pi, pj, packing.L, packing.gamma)
    dsum = 0.5 * (packing.diam[pi] + packing.diam[pj])
    ok = rx * rx + ry * ry < dsum * dsum
    return pi[ok], pj[ok]


def coordination(packing, active=None) -> np.ndarray:
    """Z_i: number of touching partners of each grain among the ``active`` ones (default all);
    inactive grains get Z = 0.

    Parameters
    ----------
    packing : Packing
        State to scan.
    active : (N,) bool ndarray, optional
        Grains still in the backbone.

    Returns
    -------
    (N,) int ndarray
        Contact numbers Z_i.
    """
    n = packing.n
    pi, pj = touching_pairs(packing)
    act = np.ones(n, bool) if active is None else np.asarray(active, bool)
    ok = act[pi] & act[pj]
    z = np.bincount(pi[ok], minlength=n) + np.bincount(pj[ok], minlength=n)
    z[~act] = 0
    return z


@dataclass
class RattlerResult:
    """Outcome of the iterated rattler removal (App. D.1).

    Attributes
    ----------
    rattler : (N,) bool ndarray
        True for rattlers.
    passes : int
        Removal passes until the set stopped changing.
    removed_per_pass : list of int
        Rattlers newly found in each pass.
    z : (N,) int ndarray
        Final contact numbers Z_i of the backbone (0 for rattlers).
    """

    rattler: np.ndarray
    passes: int
    removed_per_pass: list
    z: np.ndarray

    @property
    def count(self) -> int:
        """Number of rattlers."""
        return int(self.rattler.sum())

    def dof_mask(self) -> np.ndarray:
        """(3N,) mask of the degrees of freedom of non-rattlers (order x0, y0, l0, ...).

        Returns
        -------
        (3N,) bool ndarray
        """
        return np.repeat(~self.rattler, 3)


def find_rattlers(packing, z_th: int = 2, *, max_passes: int | None = None,
                  pairs=None) -> RattlerResult:
    """Iterated rattler removal with threshold Z_Th (App. D.1).

    Parameters
    ----------
    packing : Packing
        State to analyse.
    z_th : int
        Z_Th >= 0; grains with Z_i <= Z_Th are rattlers (thesis: 2).
    max_passes : int, optional
        Cap on the passes (default N + 1; each pass removes at least one grain or stops).
    pairs : (pi, pj) index arrays, optional
        The contacts to count (default :func:`touching_pairs`), e.g. only those carrying a
        force above the force-balance noise.

    Returns
    -------
    RattlerResult

    Raises
    ------
    RuntimeError
        If the cap is reached before the rattler set converged.
    """
    if isinstance(z_th, bool) or not isinstance(z_th, (int, np.integer)) or z_th < 0:
        raise ValueError(f"z_th must be an integer >= 0, got {z_th!r}")
    n = packing.n
    cap = n + 1 if max_passes is None else int(max_passes)
    if cap < 1:
        raise ValueError(f"max_passes must be >= 1, got {max_passes}")
    pi, pj = touching_pairs(packing) if pairs is None else (np.asarray(pairs[0], np.int64),
                                                             np.asarray(pairs[1], np.int64))
    active = np.ones(n, bool)
    removed = []
    for it in range(1, cap + 1):
        ok = active[pi] & active[pj]
        z = np.bincount(pi[ok], minlength=n) + np.bincount(pj[ok], minlength=n)
        new = active & (z <= z_th)
        k = int(new.sum())
        if k == 0:
            z[~active] = 0
            return RattlerResult(~active, it, removed, z)
        removed.append(k)
        active &= ~new
    raise RuntimeError(f"rattler removal did not converge in {cap} passes "
                       f"({int((~active).sum())} rattlers so far)")
