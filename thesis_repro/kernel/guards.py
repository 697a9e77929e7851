"""Entry guards of the public functions: finite state, positive sizes, no coincident grains.

The numba kernels do no checking (a NaN coordinate makes ``r^2 < ((d_i + d_j)/2)^2`` False, so
the grain silently loses its contacts; two grains at the same point divide by r = 0).  Every
public function that takes a :class:`~thesis_repro.kernel.packing.Packing` or arrays therefore calls
one of these guards first.  They are O(N): the state of a packing is checked by one compiled pass
over the bit patterns of its arrays (a float64 is non-finite iff its exponent bits are all set;
it is finite and > 0 iff its bits, read as a signed int64, lie in (0, 0x7FF0...)), integer
compares that vectorise; other arrays by one pairwise sum (finite only if every element is
finite: NaN and inf propagate).  Only when that fast test fails is the array scanned for the
first offending index.  The per-grain constants of a packing (diam, mass, inertia) are checked
when they are set and held read-only (:class:`~thesis_repro.kernel.packing.Packing`), so the
guard of every call scans only the state a run changes: q, v and the tangential histories.

What each entry checks, and why that is enough:

* :func:`check_packing` (the relaxers, integrators, matrix assemblies and analyses): all of q,
  v and (for a frictional model) xi, L and gamma.  Velocity Verlet, FIRE and the damped
  relaxation check v at their entry even where the model does not read it, since they carry it
  on (or overwrite it) over many steps.
* :func:`~thesis_repro.kernel.integrate.evaluate_forces`, on its first call (no neighbour
  list) and whenever the list must be rebuilt: the same whole guard.  On the other calls:
  L and gamma (scalars), the shapes, and

  - q through the skin test of the neighbour list, which reads every coordinate anyway:
    :func:`~thesis_repro.kernel.neighbors.needs_rebuild` answers "rebuild" for a NaN or inf
    coordinate (x, y or l) or reference position, and the rebuild path runs the whole guard
    first, which names the entry.  The rebuild decisions for finite states are unchanged.
  - v and xi where the force loop reads them, through the force: the loop checks nothing, but
    a non-finite velocity of a grain it reads (drag: every grain; dashpots: the grains of
    touching pairs) or a non-finite history of a pair in live contact makes a force component
    NaN or inf (every product with inf is inf or NaN, even with a zero factor, and NaN and
    inf survive every sum).  The call checks the force for finiteness anyway (coincident
    grains show up there), and a non-finite force is explained by checking v and xi, naming
    the entry, before the pair is looked for.  A velocity the model does not read and the
    history of a pair without live contact cannot change the force and are not refused there.
  - with ``update=True`` (the kernel writes the history) v (if read) and xi are scanned before
    the kernel runs, so that a refused call leaves the state untouched.

Coincident grains (r_ij = 0 for a touching pair) are diagnosed when a kernel raises
``ZeroDivisionError`` (so the kernels keep their speed) and where the distances are computed
anyway (the numpy assembly of matrices), which also refuse nearly coincident grains
(r_ij < ``NEAR_COINCIDENT`` (d_i + d_j)/2, whose normal is round-off).  A force kernel given
nearly coincident grains returns the full-overlap repulsion along that round-off normal, which a
relaxation then resolves like any other overlap.

Every guard raises ``ValueError`` naming the array, the first bad index and how to fix it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["check_finite", "check_packing", "check_matrix", "check_positive", "check_real",
           "check_masses", "check_model", "check_edges", "check_read_state", "coincident_pair",
           "check_no_coincident", "raise_if_coincident", "coincident_message"]

_STATE_HINT = ("pass a finite state: restart from a finite copy of the packing (a state turns "
               "non-finite when an explicit integration or relaxation diverged, time step above "
               "~2/omega_max, or after an edit of its arrays)")


def _first_bad(a: np.ndarray, bad: np.ndarray):
    idx = np.unravel_index(int(np.flatnonzero(bad.ravel())[0]), a.shape)
    return tuple(int(i) for i in idx), a[idx]


def _fmt(idx) -> str:
    return "[" + ", ".join(str(i) for i in idx) + "]"


def check_finite(name: str, a, *, hint: str | None = None) -> np.ndarray:
    """Raise ValueError if the array ``a`` holds NaN or inf; returns ``a`` as an ndarray.

    The message names ``name``, the first bad index and ``hint`` (how to fix it).

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    a : array_like
        Values to check (any units).
    hint : str, optional
        How to fix it, appended to the message.

    Returns
    -------
    ndarray
        ``a`` as an ndarray.
    """
    a = np.asarray(a)
    if a.dtype == np.float64 and a.flags.c_contiguous:
        if not _nonfinite(a):           # compiled bit test (module docstring)
            return a
    elif a.dtype.kind not in "fc":
        if a.dtype.kind in "iub":
            return a
        raise ValueError(f"{name} must be a numeric array, got dtype {a.dtype}")
    elif a.size == 0 or math.isfinite(float(np.abs(np.sum(a))) if a.dtype.kind == "c"
                                    else float(np.sum(a))):
        return a
    bad = ~np.isfinite(a)
    if not bad.any():            # only an overflow of the sum: every element is finite
        return a
    idx, val = _first_bad(a, bad)
    raise ValueError(f"{name}{_fmt(idx)} is {val} ({int(bad.sum())} non-finite entries); "
                     + (hint or "pass finite values"))


def check_real(name: str, value, *, allow_inf: bool = False) -> float:
    """A finite real number (``ValueError`` naming ``name`` otherwise).

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : float
        Value to check (any units).
    allow_inf : bool
        Accept +-inf (NaN is always refused).

    Returns
    -------
    float
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {x}")
    return x


def check_positive(name: str, value) -> float:
    """A finite real number > 0 (``ValueError`` naming ``name`` otherwise).

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : float
        Value to check (any units).

    Returns
    -------
    float
    """
    x = check_real(name, value)
    if not x > 0:
        raise ValueError(f"{name} must be > 0, got {x}")
    return x


def check_masses(name: str, mass, n: int | None = None) -> np.ndarray:
    """Finite, strictly positive masses of shape (n,) or (n, 3) (or any shape if n is None).

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    mass : array_like
        Masses or generalized masses [m] (or moments of inertia [m d^2]).
    n : int, optional
        Number of grains the shape must match.

    Returns
    -------
    ndarray
        ``mass`` as a float64 ndarray.
    """
    mass = check_finite(name, np.asarray(mass, dtype=np.float64))
    if n is not None and mass.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows (one per grain or DOF), got shape "
                         f"{mass.shape}")
    if mass.size and not mass.min() > 0:
        idx, val = _first_bad(mass, ~(mass > 0))
        raise ValueError(f"{name}{_fmt(idx)} is {val}: {name} must be > 0")
    return mass


_EXP = np.uint64(0x7FF0000000000000)      # exponent bits of a float64 (all set: inf or NaN)
_E1 = np.uint64(0x0010000000000000)       # lowest exponent bit: _EXP + _E1 = the sign bit
_C = np.uint64(0x0010000000000001)        # 2^63 - (_EXP - 1)
_ONE = np.uint64(1)
_SIGN = np.uint64(63)


@njit(cache=True, nogil=True)
def _nonfinite(a):
    """True if the C-contiguous float64 array ``a`` holds a NaN or inf.

    With u the bits of an entry, (u & _EXP) + _E1 sets the sign bit iff all exponent bits are
    set; the OR of these over the array is one vectorised integer pass without branches."""
    b = a.reshape(-1).view(np.uint64)
    acc = np.uint64(0)
    for k in range(b.shape[0]):
        acc |= (b[k] & _EXP) + _E1
    return (acc >> _SIGN) != 0


@njit(cache=True, nogil=True)
def _not_positive(a):
    """True if the float64 array ``a`` has an entry that is not finite and > 0.

    The entry is finite and > 0 iff its bits u lie in [1, _EXP - 1]; with w = u - 1 (wrapping),
    the sign bit of w or of w + _C is set exactly otherwise (u = 0 wraps w; a sign bit, NaN or
    inf carries w + _C past 2^63)."""
    b = a.view(np.uint64)
    acc = np.uint64(0)
    for k in range(b.shape[0]):
        w = b[k] - _ONE
        acc |= w | (w + _C)
    return (acc >> _SIGN) != 0


@njit(cache=True, nogil=True)
def _state_code(q, v, diam, mass, inertia, xi, history):
    """0 if the shapes agree and q, v (and xi if ``history``) are finite; else a nonzero code
    (the slow path then says what failed).  The values of diam, mass and inertia are not read:
    a Packing checks them when they are set and holds them read-only."""
    n = q.shape[0]
    if (q.shape[1] != 3 or v.shape[0] != n or v.shape[1] != 3 or diam.shape[0] != n
            or mass.shape[0] != n or inertia.shape[0] != n or xi.shape[1] != 2):
        return 5
    if _nonfinite(q):
        return 1
    if _nonfinite(v):
        return 2
    if history and _nonfinite(xi):
        return 4
    return 0


_HISTORY_HINT = ("the tangential history must be finite; reset it with "
                 "packing.contacts.xi[:] = 0 or rebuild the packing")


def check_read_state(packing, name: str = "packing", *, velocities: bool = True,
                     history: bool = True):
    """Raise ValueError if ``packing.v`` (if ``velocities``) or the tangential histories (if
    ``history``) hold NaN or inf, with the messages of :func:`check_packing`.

    Used by :func:`~thesis_repro.kernel.integrate.evaluate_forces` when a force came out
    non-finite, to name the array before looking for coincident grains.

    Parameters
    ----------
    packing : Packing
        State to check (its q is known to be finite).
    name : str
        Argument name used in the error message.
    velocities, history : bool
        Which arrays the evaluation read.
    """
    if velocities:
        check_finite(f"{name}.v", packing.v, hint=_STATE_HINT)
    if history and packing.contacts.xi.size:
        check_finite(f"{name}.contacts.xi", packing.contacts.xi, hint=_HISTORY_HINT)


_PACKING = []


def check_packing(packing, name: str = "packing", *, history: bool = True):
    """Validate a Packing's state before a kernel sees it (O(N); module docstring).

    Checks the type, consistent shapes, finite q, v and (if ``history``, i.e. the model reads
    them) the tangential histories xi, a finite positive L and a finite gamma.  diam, mass and
    inertia, finite and > 0 by construction (the Packing checks them when they are set and holds
    them read-only), are checked here only when one of the other checks fails.

    Parameters
    ----------
    packing : Packing
        State to check.
    name : str
        Argument name used in the error message.
    history : bool
        Also check the tangential histories xi_T.

    Returns
    -------
    Packing
        ``packing`` itself.
    """
    if not _PACKING:
        from thesis_repro.kernel.packing import Packing
        _PACKING.append(Packing)
    if not isinstance(packing, _PACKING[0]):
        raise ValueError(f"{name} must be a Packing, got {type(packing).__name__}")
    g, L = packing.gamma, packing.L
    if not (isinstance(L, float) and 0.0 < L < math.inf and isinstance(g, float)
            and -math.inf < g < math.inf):
        return _check_packing_slow(packing, name)
    try:
        code = _state_code(packing.q, packing.v, packing.diam, packing.mass, packing.inertia,
                           packing.contacts.xi, history)
    except Exception:  # noqa: BLE001 - another dtype, layout or ndim: the slow path says which
        code = -1
    return packing if code == 0 else _check_packing_slow(packing, name, history)


def _check_packing_slow(packing, name, history=True):
    """The checks of :func:`check_packing` one by one, each naming what failed."""
    q = packing.q
    n = q.shape[0] if q.ndim == 2 else -1
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"{name}.q must have shape (N, 3), got {q.shape}")
    if packing.v.shape != (n, 3):
        raise ValueError(f"{name}.v must have shape ({n}, 3), got {packing.v.shape}")
    check_finite(f"{name}.q", q, hint=_STATE_HINT)
    check_finite(f"{name}.v", packing.v, hint=_STATE_HINT)
    for attr in ("diam", "mass", "inertia"):
        a = getattr(packing, attr)
        if np.shape(a) != (n,):
            raise ValueError(f"{name}.{attr} must have shape ({n},), got {np.shape(a)}")
        a = check_finite(f"{name}.{attr}", a, hint=f"{attr} must be finite and > 0")
        if n and not a.min() > 0:
            i = int(np.flatnonzero(~(a > 0))[0])
            raise ValueError(f"{name}.{attr}[{i}] is {a[i]}: {attr} must be > 0")
    L = packing.L
    if not (isinstance(L, (int, float, np.floating, np.integer)) and math.isfinite(L) and L > 0):
        raise ValueError(f"{name}.L must be finite and > 0, got {L!r}")
    g = packing.gamma
    if not (isinstance(g, (int, float, np.floating, np.integer)) and math.isfinite(g)):
        raise ValueError(f"{name}.gamma must be finite, got {g!r} (the strain sets the "
                         "Lees-Edwards offset gamma L)")
    xi = packing.contacts.xi
    if xi.ndim != 2 or xi.shape[1] != 2:
        raise ValueError(f"{name}.contacts.xi must have shape (P, 2), got {xi.shape}")
    if history and xi.size:
        check_finite(f"{name}.contacts.xi", xi, hint=_HISTORY_HINT)
    for attr in ("q", "v", "diam", "mass", "inertia"):
        if np.asarray(getattr(packing, attr)).dtype != np.float64:
            raise ValueError(f"{name}.{attr} must be a float64 array, got dtype "
                             f"{np.asarray(getattr(packing, attr)).dtype}")
    return packing


def check_matrix(name: str, A, shape: tuple | None = None):
    """A finite dense or scipy.sparse matrix (of ``shape`` if given); returns ``A``.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    A : ndarray or scipy.sparse matrix
        Matrix to check (any units).
    shape : tuple, optional
        Required shape.

    Returns
    -------
    ndarray or scipy.sparse matrix
        ``A`` itself.
    """
    import scipy.sparse as sp
    if sp.issparse(A):
        if shape is not None and A.shape != tuple(shape):
            raise ValueError(f"{name} must have shape {tuple(shape)}, got {A.shape}")
        data = A.data
        if data.size and (_nonfinite(data) if data.dtype == np.float64 and data.flags.c_contiguous
                          else not math.isfinite(float(np.sum(data)))):
            Acoo = A.tocoo()
            bad = ~np.isfinite(Acoo.data)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(f"{name}[{int(Acoo.row[k])}, {int(Acoo.col[k])}] is "
                                 f"{Acoo.data[k]} ({int(bad.sum())} non-finite entries); "
                                 "the matrix of a non-finite state is meaningless: check the "
                                 "packing (thesis_repro.kernel.guards.check_packing)")
        return A
    try:
        a = np.asarray(A)
    except Exception:  # noqa: BLE001
        raise ValueError(f"{name} must be a matrix, got {type(A).__name__}") from None
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-d matrix, got shape {a.shape}")
    if shape is not None and a.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {a.shape}")
    check_finite(name, a, hint="the matrix of a non-finite state is meaningless: check the "
                               "packing (thesis_repro.kernel.guards.check_packing)")
    return A


def check_model(model, name: str = "model"):
    """A :class:`~thesis_repro.kernel.model.ContactModel` (ValueError naming ``name`` otherwise).

    Parameters
    ----------
    model : object
        Value to check.
    name : str
        Argument name used in the error message.

    Returns
    -------
    ContactModel
        ``model`` itself.
    """
    from thesis_repro.kernel.model import ContactModel
    if not isinstance(model, ContactModel):
        raise ValueError(f"{name} must be a ContactModel (e.g. thesis_harmonic(1.0)), got "
                         f"{type(model).__name__}")
    return model


def check_edges(edges, name: str = "edges") -> np.ndarray:
    """Finite, strictly increasing bin edges (at least two).

    Parameters
    ----------
    edges : array_like
        Bin edges (units of the binned quantity).
    name : str
        Argument name used in the error message.

    Returns
    -------
    ndarray
        ``edges`` as a float64 ndarray.
    """
    e = check_finite(name, np.asarray(edges, dtype=np.float64))
    if e.ndim != 1 or e.size < 2 or not np.all(np.diff(e) > 0):
        raise ValueError(f"{name} must be a 1-d, strictly increasing array of >= 2 bin edges")
    return e


# --- coincident grains ---------------------------------------------------------------------
def coincident_message(i: int, j: int, packing=None, r: float = 0.0) -> str:
    """The error message for grains i and j at (near) zero distance, with how to fix it.

    Parameters
    ----------
    i, j : int
        Grain indices.
    packing : Packing, optional
        Names the position of grain i when given.
    r : float
        Their distance [d]; 0 for coincident grains.

    Returns
    -------
    str
    """
    where = ""
    if packing is not None:
        where = f" at ({packing.q[i, 0]:.6g}, {packing.q[i, 1]:.6g})"
    what = ("coincide" + where + " (r_ij = 0, the contact normal is undefined)" if r == 0 else
            f"nearly coincide{where} (r_ij = {r:.3g} d, the contact normal is round-off)")
    return (f"grains {i} and {j} of the packing {what}: move one of them (e.g. a random start from new_packing with "
            "another seed, or packing.q[j, :2] += 1e-3) before computing forces")


def coincident_pair(packing):
    """First neighbor pair (i, j) at zero distance through the Lees-Edwards images, or None.

    Parameters
    ----------
    packing : Packing
        State to scan (its neighbor list is brought up to date).

    Returns
    -------
    tuple of int or None
    """
    packing.ensure_contacts()
    c = packing.contacts
    if c.pi.size == 0:
        return None
    q, L = packing.q, packing.L
    rx = q[c.pi, 0] - q[c.pj, 0]
    ry = q[c.pi, 1] - q[c.pj, 1]
    k = np.floor(ry / L + 0.5)                   # minimum image, as in geometry.minimum_image
    ry = ry - k * L
    rx = rx - k * packing.offset
    rx = rx - L * np.floor(rx / L + 0.5)
    zero = (rx * rx + ry * ry) == 0.0
    if not zero.any():
        return None
    p = int(np.flatnonzero(zero)[0])
    return int(c.pi[p]), int(c.pj[p])


def raise_if_coincident(packing):
    """Raise ValueError if two neighbor grains coincide (called when a kernel divided by 0).

    Parameters
    ----------
    packing : Packing
        State to scan.
    """
    pair = coincident_pair(packing)
    if pair is not None:
        raise ValueError(coincident_message(*pair, packing))


#: Relative distance r_ij / ((d_i + d_j)/2) below which the matrix assemblies refuse a contact:
#: the normal n = r_ij / |r_ij| then carries the round-off eps L of the coordinates magnified by
#: L / r_ij >~ 1e7 (a relative error of the normal above ~1e-8 for L ~ 5 d).
NEAR_COINCIDENT = 1e-8


def check_no_coincident(r, i, j, packing=None, dsum=None):
    """Raise ValueError if a computed contact distance array ``r`` has a zero, or (with the
    contact diameters ``dsum``) an entry below ``NEAR_COINCIDENT * dsum``.

    Parameters
    ----------
    r : (C,) ndarray
        Contact distances |r_ij| [d].
    i, j : (C,) int ndarrays
        Pair indices of each distance.
    packing : Packing, optional
        Names the position in the message.
    dsum : (C,) ndarray, optional
        Contact distances (d_i + d_j) / 2 [d].
    """
    if not r.size:
        return
    bound = 0.0 if dsum is None else NEAR_COINCIDENT * dsum
    bad = ~(r > bound)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(coincident_message(int(i[k]), int(j[k]), packing, float(r[k])))
