"""Packing state: bidisperse disks in a square Lees–Edwards box.

Internal units: the large diameter d, the mass m of a large grain, and k_N (Sec. 3.2, 4.2).
Grains are 50:50 of diameters d and d/1.4 with m_i = m (d_i/d)^2 and I_i = m_i d_i^2 / 8, so the
inertia conjugate to l_i = d_i theta_i / 2 is 4 I_i / d_i^2 = m_i / 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from thesis_repro.kernel.guards import _not_positive, check_finite, check_real
from thesis_repro.kernel.neighbors import Contacts

SIZE_RATIO = 1.4


def _as_int(name, value, *, minimum):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value


def check_phi(phi, name="phi"):
    """Validate an area fraction: a finite float in (0, 1).

    Parameters
    ----------
    phi : float
        Area fraction [dimensionless].
    name : str
        Argument name used in the error message.

    Returns
    -------
    float
        ``phi`` as a float.

    Raises
    ------
    ValueError
        If ``phi`` is not a finite number in (0, 1).
    """
    try:
        phi = float(phi)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in (0, 1), got {phi!r}") from None
    if not (0.0 < phi < 1.0):
        raise ValueError(f"{name} must lie in (0, 1), got {phi}")
    return phi


def bidisperse_diameters(n: int) -> np.ndarray:
    """Diameters of an N-grain 50:50 mixture of d = 1 and d/1.4 (first half large) [d].

    Parameters
    ----------
    n : int
        Number of grains N (even, >= 2).

    Returns
    -------
    (N,) ndarray
        Diameters [d]: ``n // 2`` of 1, then ``n // 2`` of 1/1.4.

    Raises
    ------
    ValueError
        If ``n`` is odd or below 2.
    """
    n = _as_int("N", n, minimum=2)
    if n % 2:
        raise ValueError(f"N must be even for a 50:50 mixture, got {n}")
    d = np.ones(n)
    d[n // 2:] = 1.0 / SIZE_RATIO
    return d


def box_side(diam: np.ndarray, phi: float) -> float:
    """Side L of the square box at area fraction phi = sum(pi d_i^2 / 4) / L^2 [d].

    Parameters
    ----------
    diam : (N,) ndarray
        Diameters [d].
    phi : float
        Area fraction [dimensionless], in (0, 1).

    Returns
    -------
    float
        Box side L [d].
    """
    phi = check_phi(phi)
    return math.sqrt(float(np.sum(np.pi * diam**2 / 4.0)) / phi)


_STATE_ARRAYS = frozenset(("q", "v"))
_CONSTANTS = frozenset(("diam", "mass", "inertia"))


def _constant_array(name: str, value) -> np.ndarray:
    """A per-grain constant of a :class:`Packing` as a validated, read-only float64 array.

    A read-only array that owns its memory (that of another packing) is kept; anything else is
    copied, so that no reference held outside the packing can change the values.

    Parameters
    ----------
    name : str
        Attribute name (``diam``, ``mass`` or ``inertia``), used in the error message.
    value : array_like
        One value per grain: diameters [d], masses [m] or moments of inertia [m d^2].

    Returns
    -------
    (N,) ndarray
        C-contiguous, ``flags.writeable`` False.

    Raises
    ------
    ValueError
        If ``value`` is not 1-d, or an entry is not finite and > 0 (the first one is named).
    """
    a = np.ascontiguousarray(value, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"packing.{name} must have shape (N,) (one entry per grain), got "
                         f"{a.shape}")
    if a.flags.writeable or not a.flags.owndata:
        a = a.copy()
    if a.size and _not_positive(a):               # compiled bit test (guards module docstring)
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"packing.{name}[{i}] is {a[i]} ({int(bad.sum())} non-finite "
                             f"entries): {name} must be finite and > 0")
        i = int(np.flatnonzero(~(a > 0))[0])
        raise ValueError(f"packing.{name}[{i}] is {a[i]}: {name} must be > 0")
    a.flags.writeable = False
    return a


@dataclass
class Packing:
    """State of N disks: coordinates, velocities, box, strain and contact history.

    Attributes
    ----------
    q : ndarray, shape (N, 3)
        Generalized coordinates (x, y, l = d_i theta_i / 2) [d]; unwrapped.
    v : ndarray, shape (N, 3)
        Generalized velocities [d / t0].
    diam : ndarray, shape (N,)
        Diameters [d].
    mass : ndarray, shape (N,)
        Masses m_i [m].
    inertia : ndarray, shape (N,)
        Moments of inertia I_i [m d^2].
    L : float
        Box side [d].
    gamma : float
        Accumulated shear strain [dimensionless]; the Lees–Edwards image offset is gamma L.
    contacts : Contacts
        Neighbor pairs and tangential history.

    Notes
    -----
    The per-grain constants ``diam``, ``mass`` and ``inertia`` are checked (finite, > 0) when
    they are set, at construction or by assignment (``p.diam = p.diam * s``), and held as
    read-only arrays: an in-place edit (``p.diam[0] = x``) raises ``ValueError``.  The entry
    guards of the public functions (:func:`thesis_repro.kernel.guards.check_packing`) therefore
    scan only the state that changes during a run: q, v and the tangential histories.
    """

    q: np.ndarray
    v: np.ndarray
    diam: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    L: float
    gamma: float = 0.0
    contacts: Contacts = field(default_factory=Contacts)
    _fine = None        # low parts of the positions (not a field: see _fine_lo)

    def __setattr__(self, name, value):
        # the state arrays are always C-contiguous float64 (the layout the compiled guard and
        # kernels read), also when assigned after construction; the values of q and v are
        # checked by the guards, those of the per-grain constants here (class Notes)
        if name in _STATE_ARRAYS:
            value = np.ascontiguousarray(value, dtype=np.float64)
        elif name in _CONSTANTS:
            value = _constant_array(name, value)
        object.__setattr__(self, name, value)

    def __setstate__(self, state):
        # unpickling and copy.deepcopy go through __setattr__ (read-only, checked constants)
        for name, value in state.items():
            setattr(self, name, value)

    def __post_init__(self):
        self.q = np.ascontiguousarray(self.q, dtype=np.float64)
        self.v = np.ascontiguousarray(self.v, dtype=np.float64)
        n = self.q.shape[0] if self.q.ndim == 2 else -1
        if self.q.ndim != 2 or self.q.shape[1] != 3:
            raise ValueError(f"q must have shape (N, 3), got {self.q.shape}")
        for name in ("v",):
            a = getattr(self, name)
            if a.shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {a.shape}")
        for name in ("diam", "mass", "inertia"):    # values checked by __setattr__
            a = getattr(self, name)
            if a.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
        for name in ("q", "v"):
            check_finite(name, getattr(self, name), hint=f"pass finite {name}")
        L = check_real("L", self.L)
        if not L > 0:
            raise ValueError(f"L must be finite and > 0, got {L}")
        self.L = L
        self.gamma = check_real("gamma", self.gamma)
        self._fine = None

    # --- positions finer than a double (internal) -------------------------------------------
    # A relaxation to a force threshold below the resolution k ulp(L) of double coordinates
    # (FIRE, integrate.fire) keeps each position as the double-double q[i, :2] + lo[i].  The
    # part lo (|lo| <= ulp(q)/2) is stored here with the q it belongs to; the force evaluations
    # use it for every grain whose q is still that q, so an edit of q (a strain step, a move)
    # drops it for the grains edited.  q itself is the position rounded to a double, as always.
    def _fine_lo(self):
        """(N, 2) low parts of the positions (zero where q changed since they were set), or
        None when there are none."""
        f = self._fine
        if f is None or self.q.ndim != 2 or f[0].shape != (self.n, 2):
            return None
        keep = np.all(f[0] == self.q[:, :2], axis=1)
        if not keep.any():
            return None
        return np.where(keep[:, None], f[1], 0.0)

    def _set_fine_lo(self, lo):
        self._fine = None if lo is None else (self.q[:, :2].copy(), np.array(lo, dtype=np.float64))

    # --- derived quantities --------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of grains N."""
        return self.q.shape[0]

    @property
    def phi(self) -> float:
        """Area fraction sum(pi d^2/4) / L^2."""
        return float(np.sum(np.pi * self.diam**2 / 4.0)) / self.L**2

    @property
    def offset(self) -> float:
        """Lees–Edwards image offset gamma L [d]."""
        return self.gamma * self.L

    @property
    def gmass(self) -> np.ndarray:
        """Generalized masses (m_i, m_i, 4 I_i / d_i^2), shape (N, 3) — the matrix M of Sec. 3.2."""
        g = np.empty((self.n, 3))
        g[:, 0] = self.mass
        g[:, 1] = self.mass
        g[:, 2] = 4.0 * self.inertia / self.diam**2
        return g

    @property
    def theta(self) -> np.ndarray:
        """Rotation angles theta_i = 2 l_i / d_i [rad]."""
        return 2.0 * self.q[:, 2] / self.diam

    def copy(self) -> "Packing":
        """Deep copy (arrays, contact history and the low parts of double-double positions),
        independent of this packing.

        The read-only per-grain constants ``diam``, ``mass`` and ``inertia`` are shared (neither
        packing can change them in place; an assignment replaces the array of one packing).

        Returns
        -------
        Packing
        """
        c = Packing(self.q.copy(), self.v.copy(), self.diam, self.mass, self.inertia, self.L,
                    self.gamma, self.contacts.copy())
        if self._fine is not None:
            c._fine = (self._fine[0].copy(), self._fine[1].copy())
        return c

    def ensure_contacts(self):
        """Make the neighbor list valid for the current coordinates (rebuilding if stale)."""
        self.contacts.ensure(self.q, self.diam, self.L, self.gamma)

    def wrapped_positions(self) -> np.ndarray:
        """Positions folded into the primary box [0, L)^2 through Lees–Edwards images.

        Returns
        -------
        (N, 2) ndarray
            Folded positions [d].
        """
        from thesis_repro.kernel.geometry import wrap_positions
        return wrap_positions(self.q, self.L, self.offset)


def new_packing(n: int, phi: float, *, seed=None, rng: np.random.Generator | None = None,
                skin: float = 0.3) -> Packing:
    """Uniformly random bidisperse disks at area fraction phi (overlaps allowed).

    Parameters
    ----------
    n : int
        Number of grains N (even, >= 2).
    phi : float
        Area fraction [dimensionless], in (0, 1).
    seed : int, optional
        Seed of ``numpy.random.default_rng`` (used when ``rng`` is not given).
    rng : numpy.random.Generator, optional
        Source of randomness; same seed, same packing, bit for bit.
    skin : float
        Verlet skin of the neighbor list [d].

    Returns
    -------
    Packing
        At rest (v = 0), gamma = 0, with an empty contact list.
    """
    diam = bidisperse_diameters(n)
    L = box_side(diam, phi)
    if rng is None:
        rng = np.random.default_rng(seed)
    q = np.zeros((n, 3))
    q[:, :2] = rng.uniform(0.0, L, size=(n, 2))
    mass = diam**2
    inertia = mass * diam**2 / 8.0
    return Packing(q, np.zeros((n, 3)), diam, mass, inertia, L, 0.0, Contacts(skin))


# --------------------------------------------------------------------------------------------
# a Packing as a dict of arrays (store records, checkpoints, AQS events, GSD logs)
# --------------------------------------------------------------------------------------------
def packing_arrays(p: Packing, prefix: str = "") -> dict:
    """Arrays that restore a :class:`Packing` exactly, its neighbour list included.

    With the reference state restored, the skin test of the restored packing takes the decisions
    the original would have taken, so a run continued from these arrays is bit for bit the
    uninterrupted run.

    Parameters
    ----------
    p : Packing
        The packing.
    prefix : str
        Prefix of every key (several packings in one file).

    Returns
    -------
    dict
        Keys (each with ``prefix``): ``q`` (N, 3) [d], ``v`` (N, 3) [d/t0], ``diam``, ``mass``,
        ``inertia``; the neighbour list ``pi, pj`` (pairs), ``xi`` (tangential histories xi_T [d]),
        ``touch``, ``qref`` (positions at the last rebuild; (0, 2) when none) and ``scal`` =
        [L, gamma, skin, gamma at the last rebuild, L at the last rebuild (NaN when none), number
        of rebuilds, skin of the last rebuild].
    """
    c = p.contacts
    return {prefix + "q": p.q, prefix + "v": p.v, prefix + "diam": p.diam,
            prefix + "mass": p.mass, prefix + "inertia": p.inertia,
            prefix + "scal": np.array([p.L, p.gamma, c.skin, c.gref,
                                       np.nan if c.Lref is None else c.Lref, c.nbuild,
                                       c._skin_used]),
            prefix + "pi": c.pi, prefix + "pj": c.pj, prefix + "xi": c.xi,
            prefix + "touch": c.touch,
            prefix + "qref": np.zeros((0, 2)) if c.qref is None else c.qref}


def packing_from_arrays(arrays, prefix: str = "") -> Packing:
    """Inverse of :func:`packing_arrays`.

    Also reads the shorter layout without the neighbour-list reference (keys ``L``, ``gamma``,
    ``skin`` instead of ``scal``, no ``qref``), in which Chapter 3's packing records are stored
    in existing result stores: the pairs and tangential histories are restored and the list is
    rebuilt at its first use, keeping the histories of the touching pairs.

    Parameters
    ----------
    arrays : mapping
        The arrays (a dict or an open ``.npz`` file).
    prefix : str
        Prefix of the keys of this packing.

    Returns
    -------
    Packing
        The restored packing.
    """
    a = {k[len(prefix):]: arrays[k] for k in arrays if k.startswith(prefix)}
    full = "scal" in a
    s = a["scal"] if full else None
    c = Contacts(float(s[2]) if full else float(a["skin"]))
    c.pi = np.array(a["pi"], np.int64)
    c.pj = np.array(a["pj"], np.int64)
    c.xi = np.array(a["xi"], np.float64).reshape(-1, 2)
    c.touch = np.array(a["touch"], np.uint8)
    if full:
        qref = np.array(a["qref"], np.float64)
        c.qref = qref if qref.shape[0] else None
        c.gref = float(s[3])
        c.Lref = None if np.isnan(s[4]) else float(s[4])
        c.nbuild = int(s[5])
        c._skin_used = float(s[6])
        L, gamma = float(s[0]), float(s[1])
    else:
        L, gamma = float(a["L"]), float(a["gamma"])
    return Packing(np.array(a["q"]), np.array(a["v"]), np.array(a["diam"]), np.array(a["mass"]),
                   np.array(a["inertia"]), L, gamma, c)
