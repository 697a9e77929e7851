"""Time integration: velocity Verlet for velocity-dependent forces and FIRE.

* :func:`velocity_verlet` — Eqs. (2.42)–(2.44): the force at t + dt is evaluated with the
  half-step velocity Q(t) = qdot(t) + dt f(t)/2, and the tangential history is advanced by the
  displacement dq = q(t + dt) - q(t) = dt Q(t).
* :func:`fire` — Sec. 2.3.1 with the erratum of SPEC §2: after each velocity-Verlet step
  (2.18)–(2.19), P = F . v; if P > 0, v <- (1 - chi) v + chi |v| F^ (Bitzek et al. 2006; the
  thesis's Eq. 2.20 prints the opposite mixing); after more than N_min steps with P > 0,
  dt <- min(f_inc dt, dt_max) and chi <- f_chi chi; if P <= 0, v <- 0, chi <- chi_start,
  dt <- f_dec dt.  Norms and the power are over the whole 3N-vector.  The tangential history
  follows the displacements, so FIRE also relaxes frictional packings ("FIRE with history").

Both loops run in numba and rebuild the neighbor list themselves when the skin is exhausted.
Every loop has an iteration cap and returns its status.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit, types

from thesis_repro.kernel.forces import (
    contact_distances, max_abs, pair_images, pair_kernel)
from thesis_repro.kernel.guards import (
    _nonfinite, check_finite, check_packing, check_read_state, check_real,
    raise_if_coincident)
from thesis_repro.kernel.model import ContactModel
from thesis_repro.kernel.neighbors import max_disp2, needs_rebuild, rebuild_pairs, spatial_order
from thesis_repro.kernel.packing import Packing

#: F_Th of the thesis in internal units: 1e-14 k_N d^{3/2} (Hertz) and 1e-14 k_N d (Hooke)
#: (Secs. 3.3 and 4.5): a state is force-balanced when max |F~_i^alpha| < F_TH.
F_TH = 1e-14


@dataclass
class RelaxStatus:
    """Outcome of a relaxation or integration loop.

    Attributes
    ----------
    converged : bool
        True when max_i,alpha |F~_i^alpha| < ``tol`` was reached.
    iterations : int
        Iterations (time steps) taken.
    residual : float
        max_i,alpha |F~_i^alpha| at exit [force units of the model].
    tol : float
        The requested threshold [force units of the model].
    method : str
        Which loop produced it.
    """

    converged: bool
    iterations: int
    residual: float
    tol: float
    method: str = ""

    def raise_if_failed(self):
        """Raise if the loop did not converge, else return this status.

        Returns
        -------
        RelaxStatus
            ``self``.

        Raises
        ------
        RuntimeError
            With the residual reached and the iteration count.
        """
        if not self.converged:
            raise RuntimeError(
                f"{self.method} did not converge: residual {self.residual:.3e} after "
                f"{self.iterations} iterations (tol {self.tol:.1e}); raise max_iter or loosen tol")
        return self

    def __bool__(self):
        return self.converged


class NotConvergedError(RuntimeError):
    """Raised when an iteration cap is hit; carries the :class:`RelaxStatus`.

    Parameters
    ----------
    status : RelaxStatus
        The unconverged status (kept as ``.status``).
    """

    def __init__(self, status: RelaxStatus):
        self.status = status
        super().__init__(
            f"{status.method} did not converge: residual {status.residual:.3e} after "
            f"{status.iterations} iterations (tol {status.tol:.1e})")


def _check_dt(dt, name="dt"):
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {dt!r}") from None
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"{name} must be finite and > 0, got {dt}")
    return dt


def _check_count(name, value, minimum=0):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


#: Side of the cells that set the particle memory order inside the loops [d]
#: (neighbors.spatial_order): about one large grain, so a cell row is a few cache lines.
SORT_WIDTH = 1.0


@njit(nogil=True, boundscheck=False)
def _gather(dst, src, perm):
    """dst[s] = src[perm[s]] row by row."""
    for s in range(perm.shape[0]):
        for a in range(src.shape[1]):
            dst[s, a] = src[perm[s], a]


@njit(nogil=True, boundscheck=False)
def _scatter(dst, src, perm):
    """dst[perm[s]] = src[s] row by row (the inverse of :func:`_gather`)."""
    for s in range(perm.shape[0]):
        for a in range(src.shape[1]):
            dst[perm[s], a] = src[s, a]


@njit(nogil=True, boundscheck=False)
def _inverse(perm):
    inv = np.empty(perm.shape[0], np.int64)
    for s in range(perm.shape[0]):
        inv[perm[s]] = s
    return inv


@njit(nogil=True, boundscheck=False)
def _memory_pairs(inv, pi, pj, xi, touch, qs, ds, L, offset):
    """The pair list in memory order: indices a = inv[i], b = inv[j] of the cell-ordered
    particle data, oriented a < b and sorted by a N + b, so that the kernel sweeps the data
    in memory order; with their histories and periodic images.

    A pair stored as (b, a) has r_ba = -r_ab and xi_ba = -xi_ab; every floating-point result
    of the kernel for it is the exact negative (or, for the symmetric terms, the same value),
    so each pair contributes exactly what it contributes in the caller's orientation: only
    the order in which the contributions are summed changes.

    The images (forces.pair_images) stay valid until the next rebuild: a pair that touches
    at a later time t sits within d_max + 2 skin <= L/2 of that image here (each separation
    moves by at most the skin from the build to here and from the build to t, Lees–Edwards
    drift |Delta gamma| L included, neighbors.needs_rebuild; Contacts.effective_skin keeps
    skin <= (L/2 - d_max)/2), and every other image of it is farther than L/2 (every nonzero
    Lees–Edwards lattice vector is at least L long); a pair that does not touch at t is out of
    contact with either image.

    Returns
    -------
    o (P,) position in the caller's list of each memory-order pair; flip (P,) bool, stored
    reversed; si, sj (P,) int32; kimg, mimg (P,) int32; dsum (P,) (d_i + d_j)/2; xs (P,2),
    ts (P,) uint8.
    """
    n = inv.shape[0]
    m = pi.shape[0]
    key = np.empty(m, np.int64)
    for p in range(m):
        a = inv[pi[p]]
        b = inv[pj[p]]
        key[p] = min(a, b) * n + max(a, b)
    o = np.argsort(key)
    si = np.empty(m, np.int32)
    sj = np.empty(m, np.int32)
    flip = np.empty(m, np.bool_)
    xs = np.empty((m, 2))
    ts = np.empty(m, np.uint8)
    for p in range(m):
        t = o[p]
        a = inv[pi[t]]
        b = inv[pj[t]]
        f = a > b
        flip[p] = f
        si[p] = min(a, b)
        sj[p] = max(a, b)
        if f:
            xs[p, 0] = -xi[t, 0]
            xs[p, 1] = -xi[t, 1]
        else:
            xs[p, 0] = xi[t, 0]
            xs[p, 1] = xi[t, 1]
        ts[p] = touch[t]
    kimg = np.empty(m, np.int32)
    mimg = np.empty(m, np.int32)
    pair_images(qs, si, sj, L, offset, kimg, mimg)
    dsum = contact_distances(ds, si, sj)
    return o, flip, si, sj, kimg, mimg, dsum, xs, ts


@njit(nogil=True, boundscheck=False)
def _user_history(o, flip, xs, ts, xi, touch):
    """Write the memory-order histories back into the caller's list (inverse of
    :func:`_memory_pairs`)."""
    for p in range(o.shape[0]):
        t = o[p]
        if flip[p]:
            xi[t, 0] = -xs[p, 0]
            xi[t, 1] = -xs[p, 1]
        else:
            xi[t, 0] = xs[p, 0]
            xi[t, 1] = xs[p, 1]
        touch[t] = ts[p]


@njit(nogil=True, boundscheck=False, error_model="numpy")
def _kick_drift(q, v, Q, dq, F, gm, acc, hdt, dt, kick, first):
    """One velocity-Verlet update of every component (flat arrays): [v = Q + dt F/(2M),
    Eq. (2.44), if ``kick``], Q = v + dt a/2 (Eq. 2.43) with a = F/M (``acc`` at the first
    step), dq = dt Q, q += dq (Eq. 2.42).

    Compiled with ``error_model="numpy"``: without the zero-divisor check of Python's
    semantics LLVM vectorises the division F/M (the masses are checked positive where a
    packing is made, so the check could never fire); the quotients are the same IEEE ones."""
    if first:
        for t in range(q.shape[0]):
            Q[t] = v[t] + hdt * acc[t]
            dq[t] = dt * Q[t]
            q[t] += dq[t]
    elif kick:
        for t in range(q.shape[0]):
            ai = F[t] / gm[t]
            v[t] = Q[t] + hdt * ai
            Q[t] = v[t] + hdt * ai
            dq[t] = dt * Q[t]
            q[t] += dq[t]
    else:
        for t in range(q.shape[0]):
            Q[t] = v[t] + hdt * (F[t] / gm[t])
            dq[t] = dt * Q[t]
            q[t] += dq[t]


@lru_cache(maxsize=None)
def _vv_loop(static_key):
    """Velocity-Verlet loop: flat passes over the grains and one force-kernel call per step.

    Per step: [second half-kick of the previous step, v = Q + dt F/(2M) (Eq. 2.44), recording],
    half-kick Q = v + dt F/(2M) (Eq. 2.43) and drift q += dq = dt Q (Eq. 2.42) over the flat
    3N components (vectorised), the largest displacement since the neighbor build, the skin
    test, a rebuild if needed, and one force-kernel call.  Every grain's floating-point
    operations are those of the literal three-pass transcription (tests/reference_loops.py);
    F / M stays a division (a precomputed inverse mass would round differently).

    Memory order: at entry the particle data are copied in cell order
    (neighbors.spatial_order, fixed for the call) and the pair list is held in that order with
    its periodic images stored (_memory_pairs), so the kernel sweeps neighbouring data; the
    caller's arrays (and the pair list, sorted by i N + j) are written back at the end and
    at each rebuild.  Each pair force is exactly what it is in the caller's numbering; the
    per-grain sums of pair forces run in the memory order, so results differ from the
    caller-order sums by round-off only.  The order depends only on the positions at entry,
    not on the skin or on when rebuilds happen.
    """
    kernel = pair_kernel(static_key, observe=False)     # obs is not read during the steps

    @njit(nogil=True, boundscheck=False)
    def loop(q, v, acc, F, diam, gmass, L, gamma, gdot, dt, nsteps,
             pi, pj, xi, touch, params, qref, gref, skin, obs, traj, every):
        n = q.shape[0]
        perm = spatial_order(q, L, gamma * L, SORT_WIDTH)
        inv = _inverse(perm)
        qs = np.empty_like(q)
        vs = np.empty_like(v)
        accs = np.empty_like(v)
        Fs = np.empty_like(F)
        gms = np.empty_like(gmass)
        ds = np.empty((n, 1))
        qrs = np.empty((n, 2))
        _gather(qs, q, perm)
        _gather(vs, v, perm)
        _gather(accs, acc, perm)
        _gather(gms, gmass, perm)
        _gather(ds, diam.reshape(n, 1), perm)
        _gather(qrs, qref, perm)
        dsv = ds[:, 0]
        o, flip, si, sj, kimg, mimg, dsum, xs, ts = _memory_pairs(
            inv, pi, pj, xi, touch, qs, dsv, L, gamma * L)
        Q = np.empty_like(v)
        dq = np.empty_like(v)
        nreb = 0
        rec = 0
        hdt = 0.5 * dt
        for s in range(nsteps):
            record = every > 0 and s > 0 and s % every == 0
            if record:
                for i in range(n):
                    for a in range(3):
                        vs[i, a] = Q[i, a] + hdt * (Fs[i, a] / gms[i, a])   # Eq. (2.44)
                        traj[rec, 0, perm[i], a] = qs[i, a]
                        traj[rec, 1, perm[i], a] = vs[i, a]
                rec += 1
            # flat passes over the 3N components, which LLVM vectorises (the divisions too)
            _kick_drift(qs.reshape(-1), vs.reshape(-1), Q.reshape(-1), dq.reshape(-1),
                        Fs.reshape(-1), gms.reshape(-1), accs.reshape(-1), hdt, dt,
                        s > 0 and not record, s == 0)
            dmax2 = max_disp2(qs, qrs)
            gamma += gdot * dt
            # 2 max |Delta r| + |Delta gamma| L > skin (neighbors.needs_rebuild)
            if 2.0 * np.sqrt(dmax2) + abs(gamma - gref) * L > skin:
                _scatter(q, qs, perm)
                _user_history(o, flip, xs, ts, xi, touch)
                pi, pj, xi, touch = rebuild_pairs(q, diam, L, gamma * L, skin, pi, pj, xi, touch)
                for i in range(n):
                    qref[i, 0] = q[i, 0]
                    qref[i, 1] = q[i, 1]
                    qrs[i, 0] = qs[i, 0]
                    qrs[i, 1] = qs[i, 1]
                o, flip, si, sj, kimg, mimg, dsum, xs, ts = _memory_pairs(
                    inv, pi, pj, xi, touch, qs, dsv, L, gamma * L)
                gref = gamma
                nreb += 1
            kernel(qs, Q, dq, dsv, gms, L, gamma * L, gdot * L, gdot * L * dt,
                   si, sj, kimg, mimg, dsum, xs, ts, params, True, Fs, obs)
        if nsteps > 0:
            record = every > 0 and nsteps % every == 0
            for i in range(n):
                for a in range(3):
                    vs[i, a] = Q[i, a] + hdt * (Fs[i, a] / gms[i, a])   # Eq. (2.44)
                    if record:
                        traj[rec, 0, perm[i], a] = qs[i, a]
                        traj[rec, 1, perm[i], a] = vs[i, a]
            _scatter(F, Fs, perm)
        _scatter(q, qs, perm)
        _scatter(v, vs, perm)
        _user_history(o, flip, xs, ts, xi, touch)
        return gamma, pi, pj, xi, touch, gref, nreb

    return loop


def _prepare(packing, model):
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")
    check_packing(packing, history=model.frictional)   # kernels do not check: a NaN grain
    #                                                  # would silently lose its contacts
    packing.ensure_contacts()
    return packing.contacts


def evaluate_forces(packing, model: ContactModel, *, update: bool = False, v=None, dq=None,
                    gamma_dot: float = 0.0, doffset: float = 0.0):
    """Generalized forces F~ = (F^x, F^y, 2T/d) on every grain and contact observables.

    Parameters
    ----------
    packing : Packing
    model : ContactModel
    update : bool
        Store the tangential history (and reset opened contacts).  False probes the force
        without changing the state.
    v : ndarray (N, 3), optional
        Velocities for the dissipative terms [d / t0] (default: ``packing.v``).
    dq : ndarray (N, 3), optional
        Displacement since the last evaluation, incrementing xi_T [d] (default: zero).
    gamma_dot, doffset : float
        Image velocity rate [1/t0] and offset increment [d] for sheared images.

    Returns
    -------
    F : ndarray (N, 3)
        Generalized force [k_N d^{3/2} for Hertz, k_N d for Hooke].
    obs : dict
        ``energy`` (elastic, [force d]), ``sigma_xy`` (Eq. 3.16), ``sigma_sym`` (Eq. 4.15),
        ``contacts`` (number of touching pairs).

    Raises
    ------
    ValueError
        Naming the array and its first bad entry, for a non-finite entry of what the evaluation
        reads, or naming the pair for coincident grains (the guards module docstring lists what
        is checked where).  A velocity the model does not read (no dashpots or drag; with
        dashpots, that of a grain without contacts) and the history of a pair without a live
        contact do not enter the force and are not refused here; the integrators check all
        of v and xi at their entry.
    """
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")
    if not isinstance(packing, Packing):
        check_packing(packing)                          # raises, naming the type
    if not (type(gamma_dot) is float and -math.inf < gamma_dot < math.inf):
        gamma_dot = check_real("gamma_dot", gamma_dot)
    if not (type(doffset) is float and -math.inf < doffset < math.inf):
        doffset = check_real("doffset", doffset)
    n = packing.n
    if v is not None:               # packing.v is checked where the kernel reads it (below)
        v = check_finite("v", np.ascontiguousarray(v, dtype=np.float64))
    if dq is not None:
        dq = check_finite("dq", np.ascontiguousarray(dq, dtype=np.float64))
    if (v is not None and v.shape != (n, 3)) or (dq is not None and dq.shape != (n, 3)):
        raise ValueError(f"v and dq must have shape ({n}, 3)")
    c = packing.contacts
    L, g = packing.L, packing.gamma
    history = model.frictional
    if type(L) is not float or type(g) is not float or c.qref is None or c.Lref != L:
        _prepare(packing, model)    # the guard one check at a time, then the first build
        L, g = float(L), float(g)
    F = np.empty((n, 3))
    obs = np.zeros(4)
    run = _evaluate_kernel(model.static_key)
    lo = None if packing._fine is None else packing._fine_lo()
    args = (packing.q, packing.v if v is None else v, _NO_DQ if dq is None else dq,
            packing.diam, packing.mass, packing.inertia, _NO_LO if lo is None else lo, L, g,
            gamma_dot * L, doffset)
    try:
        for _ in range(2):
            code = run(*args, c.pi, c.pj, c.xi, c.touch, c.qref, c.gref, c.skin_used,
                       model.params(), bool(update), history, _GUARDS, F, obs)
            if code != _STALE:
                break
            # a rebuild, or a non-finite coordinate (the skin test answers True for it): the
            # whole guard, which names a bad entry, before the list is rebuilt
            check_packing(packing, history=history)
            packing.ensure_contacts()
    except ZeroDivisionError:       # r_ij = 0: name the pair instead of a bare division error
        raise_if_coincident(packing)
        raise
    except TypeError:               # an array of another shape than a Packing's: name it
        check_packing(packing, history=history)
        raise
    if code == _NONFINITE_F:
        # a non-finite v or history where the kernel read it, or r_ij = 0 (the kernel's numpy
        # error model turns it into NaN): name the array, else the pair.  With ``update`` both
        # were scanned before the kernel, which may itself have written a NaN history at r = 0.
        if not update:
            check_read_state(packing, velocities=v is None and model.velocity_dependent,
                             history=history)    # a v passed was checked above
        raise_if_coincident(packing)
    elif code != 0:                 # the guard failed: say what, one check at a time
        check_packing(packing, history=history)
        raise RuntimeError(f"state guard code {code} not explained by check_packing")
    L2 = L**2
    return F, {"energy": obs[0], "sigma_xy": -obs[1] / L2,
               "sigma_sym": -0.5 * (obs[1] + obs[2]) / L2, "contacts": int(obs[3])}


#: Entry guard of :func:`evaluate_forces` on (False only where a benchmark measures its cost).
_GUARDS = True
_STALE = 7                  # the neighbour list must be rebuilt before the evaluation
_NONFINITE_F = 6            # a force came out non-finite (a bad v or history read, or r_ij = 0)
_NO_DQ = np.zeros((0, 3))   # dq not given: zero displacement (allocated inside the kernel)
_NO_LO = np.zeros((0, 2))   # positions are the doubles q (no Packing._fine_lo)


@lru_cache(maxsize=None)
def _evaluate_kernel(static_key: tuple):
    """The guard, the skin test and the force kernel of :func:`evaluate_forces` in one compiled
    call (one dispatch instead of four).

    Returns 0; 8 for a non-finite L or gamma, 5 for inconsistent shapes, or (only for a call
    that writes the history, ``update``) 2 / 4 for a non-finite v / xi that the kernel would
    read, when the state fails the guard (nothing evaluated); ``_STALE`` when the skin test
    fails, i.e. the neighbour list must be rebuilt or a coordinate of q (or gamma) is not
    finite (``neighbors.needs_rebuild``; nothing evaluated); or ``_NONFINITE_F`` when a force
    came out non-finite: a non-finite v or history where the kernel read it propagates to the
    force of that grain, as does r_ij = 0.  The per-pair loop checks nothing."""
    pk = pair_kernel(static_key)
    pk_lo = pair_kernel(static_key, True)
    drag = static_key[6]
    reads_v = static_key[5] or drag                 # dashpots or drag (velocity_dependent)

    # one explicit signature, the types a Packing and its Contacts hold: an array of another
    # dtype, layout or dimension raises TypeError at the call instead of compiling a variant
    # (diam, mass and inertia are read-only; a writable array converts to that type)
    f2, f1, f, b = types.float64[:, ::1], types.float64[::1], types.float64, types.boolean
    c1, i1 = types.Array(types.float64, 1, "C", readonly=True), types.int64[::1]
    sig = types.int64(f2, f2, f2, c1, c1, c1, f2, f, f, f, f, i1, i1, f2, types.uint8[::1], f2,
                      f, f, f1, b, b, b, f2, f1)

    @njit(sig, boundscheck=False, nogil=True)
    def run(q, v, dq, diam, mass, inertia, lo, L, gamma, voffset, doffset, pi, pj, xi, touch,
            qref, gref, skin, params, update, history, check, F, obs):
        if check:
            if not (0.0 < L < np.inf and -np.inf < gamma < np.inf):
                return 8
            # the shape test of guards._state_code, written out: a compiled call that takes the
            # arrays (also one numba inlines) measurably costs more here, at N = 128
            n = q.shape[0]
            if (q.shape[1] != 3 or v.shape[0] != n or v.shape[1] != 3 or diam.shape[0] != n
                    or mass.shape[0] != n or inertia.shape[0] != n or xi.shape[1] != 2):
                return 5
            # the kernel writes the history only with ``update``: such a call scans what it
            # reads first, so that a refused call leaves the state as it was
            if update:
                if reads_v and _nonfinite(v):
                    return 2
                if history and _nonfinite(xi):
                    return 4
        n = q.shape[0]
        if qref.shape[0] != n:
            return _STALE
        if needs_rebuild(q, qref, L, gamma, gref, skin):
            return _STALE
        if dq.shape[0] != n:
            dq = np.zeros((n, 3))
        gm = np.empty((n if drag else 0, 3))
        if drag:
            for i in range(n):
                gm[i, 0] = mass[i]
                gm[i, 1] = mass[i]
                gm[i, 2] = 4.0 * inertia[i] / (diam[i] * diam[i])    # Packing.gmass
        offset = gamma * L
        kimg = np.empty(pi.shape[0], np.int32)
        mimg = np.empty(pi.shape[0], np.int32)
        pair_images(q, pi, pj, L, offset, kimg, mimg)
        dsum = contact_distances(diam, pi, pj)
        if lo.shape[0] == n:
            pk_lo(q, v, dq, diam, gm, L, offset, voffset, doffset, pi, pj, kimg, mimg, dsum,
                  xi, touch, params, update, F, obs, lo)
        else:
            pk(q, v, dq, diam, gm, L, offset, voffset, doffset, pi, pj, kimg, mimg, dsum, xi,
               touch, params, update, F, obs)
        if _nonfinite(F):
            return _NONFINITE_F
        return 0

    return run


def velocity_verlet(packing, model: ContactModel, dt: float, nsteps: int, *,
                    gamma_dot: float = 0.0, record_every: int = 0):
    """Advance ``packing`` in place by ``nsteps`` velocity-Verlet steps, Eqs. (2.42)–(2.44).

    Parameters
    ----------
    packing : Packing
        State advanced in place.
    model : ContactModel
        Force law.
    dt : float
        Time step [t0], > 0.
    nsteps : int
        Number of steps, >= 0.
    gamma_dot : float
        Shear rate of the Lees–Edwards images [1/t0]; the image velocity gamma_dot L enters
        the relative velocity of pairs across the sheared boundary.
    record_every : int
        If > 0, return a trajectory array of shape (nsteps // record_every, 2, N, 3) holding
        (q, qdot) after every ``record_every`` steps.

    Returns
    -------
    traj : ndarray or None
    """
    dt = _check_dt(dt)
    nsteps = _check_count("nsteps", nsteps)
    record_every = _check_count("record_every", record_every)
    if not math.isfinite(gamma_dot):
        raise ValueError(f"gamma_dot must be finite, got {gamma_dot}")
    c = _prepare(packing, model)
    n = packing.n
    gm = packing.gmass
    # the force at the start, with the current velocity (Eq. 2.33 at the first step)
    F, _ = evaluate_forces(packing, model, update=True, gamma_dot=gamma_dot)
    acc = F / gm
    nrec = nsteps // record_every if record_every else 0
    traj = np.zeros((max(nrec, 1), 2, n, 3))
    obs = np.zeros(4)
    loop = _vv_loop(model.static_key)
    q_entry = packing.q[:, :2].copy()
    try:
        gamma, c.pi, c.pj, c.xi, c.touch, c.gref, nreb = loop(
            packing.q, packing.v, acc, F, packing.diam, gm, packing.L, packing.gamma,
            float(gamma_dot), dt, nsteps, c.pi, c.pj, c.xi, c.touch, model.params(), c.qref,
            c.gref, c.skin_used, obs, traj, record_every)
    except ZeroDivisionError:   # entry state checked above: grains met at r = 0 while blowing up
        gamma = math.nan
    # A grain that moved more than a diameter per step on average has left its neighbour list
    # (rebuilds are triggered at skin/2 < d): the explicit step was unstable even if the state
    # stayed finite (grains flung to |q| ~ 1e40 have no contacts and a zero residual).
    flung = nsteps and np.max(np.abs(packing.q[:, :2] - q_entry)) > nsteps * packing.diam.max()
    if not math.isfinite(gamma) or _nonfinite(packing.q) or _nonfinite(packing.v) or flung:
        raise FloatingPointError(
            f"velocity Verlet diverged (the packing is left in an invalid state): dt = {dt} t0 "
            "is above the stability limit ~2/omega_max of the stiffest contact; use a smaller dt "
            "and restart from a copy")
    packing.gamma = gamma
    c.nbuild += nreb
    return traj[:nrec] if record_every else None


@dataclass(frozen=True)
class FireParams:
    """FIRE parameters of Sec. 2.3.1 (times in t0).

    Parameters
    ----------
    dt_ini : float
        Initial time step [t0] (0.01).
    dt_max : float
        Largest time step [t0] (10 dt_ini).
    f_inc, f_dec : float
        Factors that grow and shrink the time step [dimensionless] (1.1, 0.5).
    f_chi : float
        Factor that shrinks the mixing parameter chi [dimensionless] (0.99).
    chi_start : float
        Mixing parameter chi after a restart [dimensionless] (0.1).
    n_min : int
        Uphill-free steps before the time step may grow (5).
    """

    dt_ini: float = 0.01
    dt_max: float = 0.1
    f_inc: float = 1.1
    f_dec: float = 0.5
    f_chi: float = 0.99
    chi_start: float = 0.1
    n_min: int = 5

    def __post_init__(self):
        _check_dt(self.dt_ini, "dt_ini")
        _check_dt(self.dt_max, "dt_max")
        if not (self.f_inc >= 1 and 0 < self.f_dec < 1 and 0 < self.f_chi <= 1
                and 0 < self.chi_start < 1 and self.n_min >= 0):
            raise ValueError("FIRE parameters out of range: need f_inc >= 1, 0 < f_dec < 1, "
                             "0 < f_chi <= 1, 0 < chi_start < 1, n_min >= 0")


@njit(nogil=True, boundscheck=False, error_model="numpy")
def _fire_first_half(q, v, dq, F, gm, mode, cmix, scale, hdt, dt):
    """FIRE pass 1 on flat arrays: the velocity update decided at the end of the previous
    iteration (mode 1: v <- cmix v + scale F, the mixing of Sec. 2.3.1 with the erratum of
    SPEC §2; mode 2: v <- 0), then v += dt F/(2M), dq = dt v, q += dq (2.18)-(2.19).
    ``error_model="numpy"`` as in :func:`_kick_drift`: the division vectorises."""
    if mode == 1:
        for t in range(q.shape[0]):
            v[t] = cmix * v[t] + scale * F[t]
            v[t] += hdt * F[t] / gm[t]
            dq[t] = dt * v[t]
            q[t] += dq[t]
    elif mode == 2:
        for t in range(q.shape[0]):
            v[t] = 0.0
            v[t] += hdt * F[t] / gm[t]
            dq[t] = dt * v[t]
            q[t] += dq[t]
    else:
        for t in range(q.shape[0]):
            v[t] += hdt * F[t] / gm[t]
            dq[t] = dt * v[t]
            q[t] += dq[t]


@njit(nogil=True, boundscheck=False, error_model="numpy")
def _fire_first_half_fine(q, lo, v, dq, F, gm, mode, cmix, scale, hdt, dt):
    """:func:`_fire_first_half` on double-double positions q[:, :2] + lo: the velocity and dq
    exactly as there, the drift q + lo + dq summed error-free (TwoSum, then renormalised so
    that |lo| <= ulp(q)/2).  The rotational coordinate does not enter a separation and is
    advanced plainly."""
    for i in range(q.shape[0]):
        for a in range(3):
            if mode == 1:
                v[i, a] = cmix * v[i, a] + scale * F[i, a]
            elif mode == 2:
                v[i, a] = 0.0
            v[i, a] += hdt * F[i, a] / gm[i, a]
            d = dt * v[i, a]
            dq[i, a] = d
            if a == 2:
                q[i, 2] += d
            else:
                x = q[i, a]
                s = x + d
                bb = s - x
                e = (x - (s - bb)) + (d - bb)
                t = lo[i, a] + e
                h = s + t
                lo[i, a] = t - (h - s)
                q[i, a] = h


@njit(nogil=True, boundscheck=False, error_model="numpy")
def _fire_second_half(v, F, gm, hdt):
    """FIRE pass 2 on flat arrays: v += dt F/(2M), and the power P = F.v, |v|^2, |F|^2 and
    max |F| (a NaN counts as the largest, so a blown-up state stops).  The sums run in array
    order (no reassociation); ``error_model="numpy"`` as in :func:`_kick_drift`."""
    P = 0.0
    vv = 0.0
    ff = 0.0
    fmax = 0.0
    for t in range(v.shape[0]):
        v[t] += hdt * F[t] / gm[t]
        P += F[t] * v[t]
        vv += v[t] * v[t]
        ff += F[t] * F[t]
        x = abs(F[t])
        if not (x <= fmax):
            fmax = x
    return P, vv, ff, fmax


@lru_cache(maxsize=None)
def _fire_loop(static_key):
    """FIRE loop with two passes over the grains per iteration.

    Pass 1: the velocity update decided at the end of the previous iteration (mixing toward
    the force, or v = 0), the first half-kick, the drift, and the largest displacement since
    the neighbor build.  Pass 2 (after the force): the second half-kick, the power P = F.v,
    |v|^2, |F|^2 and max |F|.  Every grain's operations are those of the literal form
    (tests/reference_loops.py).  As in :func:`_vv_loop` the data are held in cell order with
    the pair list in memory order; the sums of pair forces and P, |v|^2, |F|^2 run in that
    order, so the iterates equal the caller-order ones to round-off.
    """
    # the contact observables are not read during the relaxation
    kernel = pair_kernel(static_key, observe=False)
    kernel_lo = pair_kernel(static_key, True, observe=False)

    @njit(nogil=True, boundscheck=False)
    def loop(q, F, diam, gmass, L, gamma, pi, pj, xi, touch, params, qref, gref, skin,
             tol, maxiter, dt0, dtmax, finc, fdec, fchi, chi0, nmin, obs, lo, fine, fine_below):
        n = q.shape[0]
        offset = gamma * L
        perm = spatial_order(q, L, offset, SORT_WIDTH)
        inv = _inverse(perm)
        qs = np.empty_like(q)
        gms = np.empty_like(gmass)
        ds = np.empty((n, 1))
        qrs = np.empty((n, 2))
        _gather(qs, q, perm)
        _gather(gms, gmass, perm)
        _gather(ds, diam.reshape(n, 1), perm)
        _gather(qrs, qref, perm)
        los = np.empty((n, 2))
        _gather(los, lo, perm)
        dsv = ds[:, 0]
        o, flip, si, sj, kimg, mimg, dsum, xs, ts = _memory_pairs(
            inv, pi, pj, xi, touch, qs, dsv, L, offset)
        Fs = np.empty_like(F)
        v = np.zeros_like(q)
        dq = np.empty_like(q)
        zero = np.zeros_like(q)
        # force at the start, history touched with a zero increment (resets opened contacts)
        if fine:
            kernel_lo(qs, zero, zero, dsv, gms, L, offset, 0.0, 0.0, si, sj, kimg, mimg, dsum,
                      xs, ts, params, True, Fs, obs, los)
        else:
            kernel(qs, zero, zero, dsv, gms, L, offset, 0.0, 0.0, si, sj, kimg, mimg, dsum, xs,
                   ts, params, True, Fs, obs)
        dt = dt0
        chi = chi0
        npos = 0
        it = 0
        fmax = max_abs(Fs)
        mode = 0            # velocity update pending from the last iteration: 0 none, 1 mix, 2 zero
        cmix = 0.0
        scale = 0.0
        qf = qs.reshape(-1)
        vf = v.reshape(-1)
        dqf = dq.reshape(-1)
        Ff = Fs.reshape(-1)
        gf = gms.reshape(-1)
        while it < maxiter and not (fmax < tol):
            it += 1
            hdt = 0.5 * dt
            if fine:
                _fire_first_half_fine(qs, los, v, dq, Fs, gms, mode, cmix, scale, hdt, dt)
            else:
                _fire_first_half(qf, vf, dqf, Ff, gf, mode, cmix, scale, hdt, dt)
            dmax2 = max_disp2(qs, qrs)
            if not (dmax2 <= L * L):
                # a grain moved by more than the box side since the last build (one skin ago):
                # the explicit step is above its stability limit; the caller reports it
                fmax = np.inf
                break
            # 2 max |Delta r| + |Delta gamma| L > skin (neighbors.needs_rebuild)
            if 2.0 * np.sqrt(dmax2) + abs(gamma - gref) * L > skin:
                _scatter(q, qs, perm)
                _user_history(o, flip, xs, ts, xi, touch)
                pi, pj, xi, touch = rebuild_pairs(q, diam, L, offset, skin, pi, pj, xi, touch)
                for i in range(n):
                    qref[i, 0] = q[i, 0]
                    qref[i, 1] = q[i, 1]
                    qrs[i, 0] = qs[i, 0]
                    qrs[i, 1] = qs[i, 1]
                o, flip, si, sj, kimg, mimg, dsum, xs, ts = _memory_pairs(
                    inv, pi, pj, xi, touch, qs, dsv, L, offset)
                gref = gamma
            if fine:
                kernel_lo(qs, zero, dq, dsv, gms, L, offset, 0.0, 0.0, si, sj, kimg, mimg,
                          dsum, xs, ts, params, True, Fs, obs, los)
            else:
                kernel(qs, zero, dq, dsv, gms, L, offset, 0.0, 0.0, si, sj, kimg, mimg, dsum,
                       xs, ts, params, True, Fs, obs)
            P, vv, ff, fmax = _fire_second_half(vf, Ff, gf, hdt)
            if fmax != fmax:
                break               # NaN force (a step above the stability limit): the caller reports it
            if fmax < fine_below and not fine:
                fine = True         # near the coordinates' force resolution: resolve below it
            if P > 0.0:
                mode = 0
                if ff > 0.0:
                    mode = 1
                    cmix = 1.0 - chi
                    scale = chi * np.sqrt(vv / ff)
                npos += 1
                if npos > nmin:
                    dt = min(dt * finc, dtmax)
                    chi *= fchi
            else:
                mode = 2
                chi = chi0
                dt *= fdec
                npos = 0
        _scatter(q, qs, perm)
        _scatter(F, Fs, perm)
        _scatter(lo, los, perm)
        _user_history(o, flip, xs, ts, xi, touch)
        return it, fmax, pi, pj, xi, touch, gref, fine

    return loop


#: Resolution of double coordinates as a force: the residual floor of FIRE on tiled FB packings
#: (N = 256 to 16384, harmonic, k = 1) was measured at 5.3 / 3.9 / 3.0 / 2.7 k ulp(max |q|)
#: (docs/kernel-speed.md).  A threshold below FINE_NEEDED_ULPS k ulp(max |q|) is taken as out
#: of reach of double positions; FIRE then resolves them below a double (Packing._fine_lo)
#: from the iteration at which max |F| < FINE_BELOW_ULPS k ulp(max |q|) on.  Above it the
#: loop is the plain double one, operation for operation.
FINE_NEEDED_ULPS = 2.5
FINE_BELOW_ULPS = 8.0


def _fine_below(packing, model, tol) -> float:
    """max |F| below which FIRE switches to double-double positions (0: never)."""
    qmax = float(np.abs(packing.q[:, :2]).max()) if packing.n else 0.0
    res = max(model.kn, model.kt) * float(np.spacing(max(qmax, 1.0)))
    return FINE_BELOW_ULPS * res if tol < FINE_NEEDED_ULPS * res else 0.0


def _raise_if_coincident_at_entry(packing, q_entry):
    """ValueError if two grains coincided in the state a loop started from (not one it reached)."""
    from thesis_repro.kernel.neighbors import Contacts
    # the state reached may be non-finite (a copy would refuse it): look at the entry state in
    # place, with a fresh neighbour list, and put the reached state back
    q_now, contacts = packing.q.copy(), packing.contacts
    packing.q[:] = q_entry
    packing.contacts = Contacts(contacts.skin)
    try:
        raise_if_coincident(packing)
    finally:
        packing.q[:] = q_now
        packing.contacts = contacts


def fire(packing, model: ContactModel, tol: float, *, max_iter: int = 10_000_000,
         params: FireParams = FireParams(), raise_on_failure: bool = False) -> RelaxStatus:
    """Relax ``packing`` in place with FIRE until max |F~_i^alpha| < tol (Sec. 2.3.1).

    Parameters
    ----------
    packing : Packing
        State relaxed in place.
    model : ContactModel
        Force law.
    tol : float
        Force threshold F_Th [force units of the model], > 0.
    max_iter : int
        Iteration cap; the returned status says whether ``tol`` was reached.
    params : FireParams
        FIRE constants (thesis values by default).
    raise_on_failure : bool
        Raise :class:`NotConvergedError` instead of returning an unconverged status.

    Returns
    -------
    RelaxStatus
        Velocities are zeroed on exit (the state is meant as a static configuration).

    Notes
    -----
    Where ``tol`` is below the force resolution of double coordinates (F_Th <
    ``FINE_NEEDED_ULPS`` k ulp(max |q|), e.g. 1e-14 for N >~ 2000 grains of the harmonic model),
    the loop keeps the positions as double-double sums q + lo from the iteration at which
    max |F| < ``FINE_BELOW_ULPS`` k ulp(max |q|) on, and the packing keeps the low parts with
    its q (``Packing._fine_lo``): ``packing.q`` is each position rounded to a double, and
    :func:`evaluate_forces` of the returned packing gives the residual reported here.
    """
    tol = _check_dt(tol, "tol")
    max_iter = _check_count("max_iter", max_iter)
    if not isinstance(params, FireParams):
        raise ValueError(f"params must be a FireParams, got {type(params).__name__}")
    c = _prepare(packing, model)
    F = np.empty((packing.n, 3))
    obs = np.zeros(4)
    loop = _fire_loop(model.static_key)
    p = params
    q_entry = packing.q.copy()      # O(N): tells a bad input from a divergence if r_ij = 0 occurs
    lo = packing._fine_lo()
    fine = lo is not None
    lo = np.zeros((packing.n, 2)) if lo is None else lo
    try:
        it, fmax, c.pi, c.pj, c.xi, c.touch, c.gref, fine = loop(
            packing.q, F, packing.diam, packing.gmass, packing.L, packing.gamma, c.pi, c.pj,
            c.xi, c.touch, model.params(), c.qref, c.gref, c.skin_used, tol, max_iter, p.dt_ini,
            p.dt_max, p.f_inc, p.f_dec, p.f_chi, p.chi_start, p.n_min, obs, lo, fine,
            _fine_below(packing, model, tol))
    except ZeroDivisionError:
        _raise_if_coincident_at_entry(packing, q_entry)  # the real cause before blaming dt_max
        it, fmax = -1, math.inf
    if not math.isfinite(fmax) or not np.all(np.isfinite(packing.q)):
        _raise_if_coincident_at_entry(packing, q_entry)  # a bad input is named before dt_max
        # an explicit step above the stability limit 2/omega_max blows the state up
        raise FloatingPointError(
            f"FIRE diverged (max |q| = {np.nanmax(np.abs(packing.q)):.3g} d; the packing is left "
            f"in an invalid state): dt_max = {p.dt_max} t0 is above the stability limit "
            f"~2/omega_max of the stiffest contact of this model (k_N = {model.kn}, "
            f"k_T = {model.kt}); pass params=FireParams(dt_max=...) smaller, e.g. "
            f"dt_max ~ 0.5 (k_N / max(k_N, k_T))^(1/2) t0, and restart from a copy")
    packing.v[:] = 0.0
    packing._set_fine_lo(lo if fine else None)
    st = RelaxStatus(bool(fmax < tol), int(it), float(fmax), tol, "FIRE")
    if raise_on_failure and not st.converged:
        raise NotConvergedError(st)
    return st
