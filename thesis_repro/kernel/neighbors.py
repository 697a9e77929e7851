"""Verlet neighbor lists built with O(N) cell lists under Lees–Edwards boundaries.

A :class:`Contacts` object holds the candidate pairs (i < j) within (d_i + d_j)/2 + skin and,
per pair, the contact history: the integrated tangential displacement xi_T (2-vector) and a
``touch`` flag.  The history survives a rebuild (matched by the pair key i N + j) and is reset
the moment a contact opens (inside the force kernel).  A rebuild is triggered when
2 max_i |Delta r_i| + |Delta gamma| L exceeds the skin, which bounds the change of every
minimum-image separation since the last build (Delta gamma L is the relative shift of sheared
images).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from thesis_repro.kernel.geometry import minimum_image, wrap_positions


@njit(cache=True, inline="always")
def _append_pair(pi, pj, npair, i, j):
    """Store pair (i, j) at index ``npair``, doubling the arrays when full; returns the arrays
    (possibly new) and the new count."""
    if npair == pi.shape[0]:
        cap = 2 * pi.shape[0]
        pi = np.concatenate((pi, np.empty(cap - pi.shape[0], np.int64)))
        pj = np.concatenate((pj, np.empty(cap - pj.shape[0], np.int64)))
    pi[npair] = i
    pj[npair] = j
    return pi, pj, npair + 1


@njit(cache=True)
def _bin_cells(q, L, offset, nc):
    """Counting-sort binning of the Lees–Edwards-wrapped positions into nc x nc square cells.

    Returns the wrapped positions w (N, 2) [d], each grain's row-major cell index and the
    prefix sums ``count`` (length nc^2 + 1): the grains of cell c are ranked
    count[c] ... count[c + 1] - 1."""
    n = q.shape[0]
    cw = L / nc
    off = offset - L * np.floor(offset / L)
    w = wrap_positions(q, L, off)
    cell = np.empty(n, dtype=np.int64)
    count = np.zeros(nc * nc + 1, dtype=np.int64)
    for i in range(n):
        cx = min(int(w[i, 0] / cw), nc - 1)
        cy = min(int(w[i, 1] / cw), nc - 1)
        cell[i] = cy * nc + cx
        count[cell[i] + 1] += 1
    for c in range(nc * nc):
        count[c + 1] += count[c]
    return w, cell, count


@njit(cache=True)
def _candidate_pairs(q, diam, L, offset, skin):
    """All pairs i < j with minimum-image distance < (d_i + d_j)/2 + skin, sorted by i N + j."""
    n = q.shape[0]
    dmax = 0.0
    for i in range(n):
        if diam[i] > dmax:
            dmax = diam[i]
    rc = dmax + skin
    nc = int(np.floor(L / rc))
    cap = 16 * n + 16       # initial capacity; _append_pair doubles it when full
    pi = np.empty(cap, dtype=np.int64)
    pj = np.empty(cap, dtype=np.int64)
    npair = 0
    if nc < 3:
        for i in range(n):
            for j in range(i + 1, n):
                rx, ry, k = minimum_image(q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], L, offset)
                cut = 0.5 * (diam[i] + diam[j]) + skin
                if rx * rx + ry * ry < cut * cut:
                    pi, pj, npair = _append_pair(pi, pj, npair, i, j)
    else:
        cw = L / nc
        off = offset - L * np.floor(offset / L)      # the same wrapped offset as _bin_cells
        w, cell, count = _bin_cells(q, L, offset, nc)
        order = np.empty(n, dtype=np.int64)
        fill = count[:-1].copy()
        for i in range(n):
            order[fill[cell[i]]] = i
            fill[cell[i]] += 1
        for i in range(n):
            cy = cell[i] // nc
            for dy in range(-1, 2):
                cyj = cy + dy
                shift = 0.0
                # images above the top row sit at x + offset, below the bottom row at x - offset
                if cyj >= nc:
                    cyj -= nc
                    shift = -off
                elif cyj < 0:
                    cyj += nc
                    shift = off
                xs = w[i, 0] + shift
                lo = int(np.floor((xs - rc) / cw))
                hi = int(np.floor((xs + rc) / cw))
                for cxx in range(lo, hi + 1):
                    c = cyj * nc + (cxx % nc)
                    for s in range(count[c], count[c + 1]):
                        j = order[s]
                        if j <= i:
                            continue
                        rx, ry, k = minimum_image(q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], L, offset)
                        cut = 0.5 * (diam[i] + diam[j]) + skin
                        if rx * rx + ry * ry < cut * cut:
                            pi, pj, npair = _append_pair(pi, pj, npair, i, j)
    pi = pi[:npair]
    pj = pj[:npair]
    key = pi * n + pj
    o = np.argsort(key)
    return pi[o].copy(), pj[o].copy()


@njit(cache=True)
def spatial_order(q, L, offset, width):
    """Particle indices in row-major order of square cells of side ~``width`` [d] (a counting
    sort of the Lees–Edwards-wrapped positions; stable, so ties keep the index order).

    Used by the integration loops to lay particle data out so that the neighbours of a grain
    sit close to it in memory; the order is a permutation of range(N), nothing more.

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped generalized coordinates (x, y, l) [d]; only x and y are read.
    L : float
        Box side [d].
    offset : float
        Lees–Edwards image offset gamma L [d].
    width : float
        Target cell side [d].

    Returns
    -------
    (N,) int64 ndarray
        The permutation.
    """
    n = q.shape[0]
    nc = max(int(np.floor(L / width)), 1)
    _, cell, count = _bin_cells(q, L, offset, nc)
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[count[cell[i]]] = i
        count[cell[i]] += 1
    return order


@njit(cache=True)
def rebuild_pairs(q, diam, L, offset, skin, pi, pj, xi, touch):
    """New candidate pairs with the history of the old list carried over (matched by key).

    A candidate is a pair whose Lees–Edwards minimum-image distance is below
    (d_i + d_j) / 2 + skin; a pair of the old list that was touching keeps its xi_T.

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped generalized coordinates [d].
    diam : (N,) ndarray
        Diameters [d].
    L : float
        Box side [d].
    offset : float
        Lees–Edwards image offset gamma L [d].
    skin : float
        Verlet skin [d].
    pi, pj : (P,) int64 ndarrays
        Old pair indices, sorted by i N + j.
    xi : (P, 2) ndarray
        Old tangential histories xi_T [d].
    touch : (P,) uint8 ndarray
        Old contact flags.

    Returns
    -------
    pi, pj : (P', ) int64 ndarrays
        New pairs, i < j, sorted by i N + j.
    xi : (P', 2) ndarray
        Carried-over histories [d] (zero for new pairs).
    touch : (P',) uint8 ndarray
        Carried-over contact flags.
    """
    n = q.shape[0]
    npi, npj = _candidate_pairs(q, diam, L, offset, skin)
    m = npi.shape[0]
    nxi = np.zeros((m, 2))
    ntouch = np.zeros(m, dtype=np.uint8)
    if pi.shape[0] > 0:
        okey = pi * n + pj
        nkey = npi * n + npj
        idx = np.searchsorted(okey, nkey)
        for p in range(m):
            a = idx[p]
            if a < okey.shape[0] and okey[a] == nkey[p] and touch[a]:
                nxi[p, 0] = xi[a, 0]
                nxi[p, 1] = xi[a, 1]
                ntouch[p] = 1
    return npi, npj, nxi, ntouch


@njit(cache=True, nogil=True, boundscheck=False)
def max_disp2(q, qref):
    """max_i |r_i - r_i^ref|^2 [d^2], the largest squared displacement since the neighbour
    build (the skin test of :func:`needs_rebuild` and of the integration loops).

    Parameters
    ----------
    q : (N, 3) ndarray
        Current coordinates [d]; only x and y are read.
    qref : (N, 2) ndarray
        Positions at the neighbour build [d].

    Returns
    -------
    float
        The largest squared displacement [d^2].
    """
    dmax2 = 0.0
    for i in range(q.shape[0]):
        dx = q[i, 0] - qref[i, 0]
        dy = q[i, 1] - qref[i, 1]
        d2 = dx * dx + dy * dy
        if d2 > dmax2:
            dmax2 = d2
    return dmax2


@njit(cache=True, nogil=True, boundscheck=False)
def needs_rebuild(q, qref, L, gamma, gref, skin):
    """True when some separation may have changed by more than the skin since the build, or
    when the state is not finite.

    The bound is 2 max_i |r_i - r_i^ref| + |gamma - gamma_ref| L: two grains each moving by the
    largest displacement, plus the shift of the Lees–Edwards images.  For finite arguments the
    test is ``2 sqrt(max_disp2(q, qref)) + |gamma - gref| L > skin``, bit for bit (the maximum of
    the squared displacements is the same double).  Beside the maximum, a running sum of
    d2_i + 0 * l_i turns NaN or inf when a coordinate of q (x, y or l) or of qref is NaN or inf,
    which the maximum would skip; the test is written ``not (... <= skin)``, so that a NaN
    gamma or gref answers True as well, and a stale reference never survives as a list that
    looks valid.  A caller that sends the True case through its whole entry guard
    (``evaluate_forces`` does) gets the finiteness of q for one more running sum in a loop that
    reads q anyway.  The sum of finite squared displacements can overflow only when their
    maximum exceeds the skin anyway.

    Parameters
    ----------
    q : (N, 3) ndarray
        Current coordinates [d].
    qref : (N, 2) ndarray
        Positions at the build [d].
    L : float
        Box side [d].
    gamma, gref : float
        Current strain and strain at the build [dimensionless].
    skin : float
        Skin used at the build [d].

    Returns
    -------
    bool
    """
    dmax2 = 0.0
    acc = 0.0
    for i in range(q.shape[0]):
        dx = q[i, 0] - qref[i, 0]
        dy = q[i, 1] - qref[i, 1]
        d2 = dx * dx + dy * dy
        if d2 > dmax2:
            dmax2 = d2
        acc += d2 + 0.0 * q[i, 2]        # 0 * l is NaN for an l that is NaN or inf
    return not (2.0 * np.sqrt(dmax2) + abs(gamma - gref) * L <= skin and acc < np.inf)


class Contacts:
    """Neighbor pairs and per-contact tangential history.

    Attributes
    ----------
    pi, pj : ndarray of int64, shape (P,)
        Pair indices, i < j, sorted by i N + j.
    xi : ndarray, shape (P, 2)
        Integrated tangential displacement xi_T of each pair [d] (Eq. 3.9); zero when not
        touching.
    touch : ndarray of uint8, shape (P,)
        1 while the pair is in contact (its history is live).
    qref : ndarray, shape (N, 2)
        Positions at the last build; ``gref`` and ``Lref`` the strain and box side then.
    skin : float
        Verlet skin [d].
    """

    def __init__(self, skin: float = 0.3):
        skin = float(skin)
        if not (np.isfinite(skin) and skin >= 0):
            raise ValueError(f"skin must be finite and >= 0 [d], got {skin}")
        self.skin = skin
        self.pi = np.zeros(0, np.int64)
        self.pj = np.zeros(0, np.int64)
        self.xi = np.zeros((0, 2))
        self.touch = np.zeros(0, np.uint8)
        self.qref = None
        self.gref = 0.0
        self.Lref = None
        self.nbuild = 0
        self._skin_used = self.skin

    def copy(self) -> "Contacts":
        """Deep copy of the pair list and its histories.

        Returns
        -------
        Contacts
        """
        c = Contacts(self.skin)
        c.pi, c.pj = self.pi.copy(), self.pj.copy()
        c.xi, c.touch = self.xi.copy(), self.touch.copy()
        c.qref = None if self.qref is None else self.qref.copy()
        c.gref, c.Lref, c.nbuild = self.gref, self.Lref, self.nbuild
        c._skin_used = self._skin_used
        return c

    def effective_skin(self, L: float, dmax: float) -> float:
        """Skin reduced where the box is small, so that a pair has one image within the cutoff.

        Parameters
        ----------
        L : float
            Box side [d].
        dmax : float
            Largest diameter [d].

        Returns
        -------
        float
            min(skin, (L/2 - dmax) / 2) [d].

        Raises
        ------
        ValueError
            If L <= 2 dmax (no valid minimum image).
        """
        room = 0.5 * L - dmax
        if room <= 0:
            raise ValueError(
                f"box side L = {L:.4g} d is too small for the minimum-image convention "
                f"(needs L > 2 d_max = {2 * dmax:.4g} d); use more grains or a lower phi")
        return min(self.skin, 0.5 * room)

    def rebuild(self, q, diam, L, gamma):
        """Rebuild the pair list at the current positions, keeping live histories.

        Parameters
        ----------
        q : (N, 3) ndarray
            Unwrapped generalized coordinates [d].
        diam : (N,) ndarray
            Diameters [d].
        L : float
            Box side [d].
        gamma : float
            Shear strain of the Lees–Edwards images [dimensionless].
        """
        skin = self.effective_skin(L, float(diam.max()))
        self.pi, self.pj, self.xi, self.touch = rebuild_pairs(
            q, diam, L, gamma * L, skin, self.pi, self.pj, self.xi, self.touch)
        self.qref = q[:, :2].copy()
        self.gref = gamma
        self.Lref = L
        self.nbuild += 1
        self._skin_used = skin

    def ensure(self, q, diam, L, gamma):
        """Rebuild if the list is stale (never built, box changed, or moved beyond the skin).

        Parameters
        ----------
        q : (N, 3) ndarray
            Unwrapped generalized coordinates [d].
        diam : (N,) ndarray
            Diameters [d].
        L : float
            Box side [d].
        gamma : float
            Shear strain of the Lees–Edwards images [dimensionless].
        """
        if (self.qref is None or self.Lref != L or self.qref.shape[0] != q.shape[0]
                or needs_rebuild(q, self.qref, L, gamma, self.gref, self._skin_used)):
            self.rebuild(q, diam, L, gamma)

    @property
    def skin_used(self) -> float:
        """Skin of the last build [d] (the configured skin, reduced in small boxes)."""
        return self._skin_used

    def touching(self):
        """Index arrays (i, j) and xi_T of the pairs currently in contact.

        Returns
        -------
        pi, pj : int64 ndarrays
            Pair indices of the touching pairs.
        xi : (C, 2) ndarray
            Their tangential histories xi_T [d].
        """
        m = self.touch.astype(bool)
        return self.pi[m], self.pj[m], self.xi[m]

    def clear_history(self):
        """Set xi_T = 0 and forget all contacts (switching friction on, Sec. 2.3.2)."""
        self.xi[:] = 0.0
        self.touch[:] = 0
