"""Force, torque and stress kernels, compiled per contact model.

:func:`force_kernel` returns a numba function specialised for the static choices of a
:class:`~thesis_repro.kernel.model.ContactModel` (branches on those choices are compile-time constants,
so LLVM removes the code a scene does not use).  Kernels are built once per combination and
cached for the process.

Kernel signature (all arrays C-contiguous float64 unless stated)::

    kernel(q, v, dq, diam, gmass, L, offset, voffset, doffset,
           pi, pj, xi, touch, params, update, F, obs)

q (N,3)
    generalized coordinates (x, y, l = d theta / 2) [d].
v (N,3)
    generalized velocities used by the dissipative forces [d / t0].
dq (N,3)
    generalized displacement since the previous evaluation [d]; it increments the tangential
    history (the kernel's increment rule, see below).  Velocity Verlet passes dt Q with Q the
    half-step velocity of Eq. (2.43).
diam (N,), gmass (N,3)
    diameters [d] and generalized masses (m_i, m_i, 4 I_i / d_i^2) [m].
L, offset, voffset, doffset
    box side, Lees–Edwards image offset gamma L, its rate and its increment since the previous
    evaluation [d, d, d/t0, d].
pi, pj (P,) int64; xi (P,2); touch (P,) uint8
    neighbor pairs and their tangential history (see ``neighbors.Contacts``).
params
    ``[k_N, k_T, mu, eta]`` (``ContactModel.params``).
update : bool
    store the new history (True during dynamics) or only read it (force probes, Jacobians).
F (N,3), obs (4,)
    outputs: generalized force (F^x, F^y, 2T/d) and
    ``[U_elastic, sum f^x r^y, sum f^y r^x, number of contacts]`` over pairs i < j.

Tangential increment rule (Eq. 3.9 / 4.10 in discrete form): with the relative generalized
displacement (dx, dy, dl_i + dl_j) of the contact points and the current normal n,

    xi_T <- xi_T + [d r_ij - (d r_ij . n) n] + u (dl_i + dl_j),      u = (n^y, -n^x),

followed, when the model projects, by xi_T <- xi_T - (xi_T . n) n.  A contact that opens has
its history reset to zero.  With Coulomb slip the total tangential force (spring + dashpot) is
capped at mu |f_N| (Eq. 2.13, |f_N| including the normal dashpot) and xi_T is rescaled so that
the spring reproduces the capped force — the Cundall–Strack rule that LAMMPS also uses.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

#: Floating-point flags of the pair kernel: only FMA contraction (a*b + c rounded once), which
#: is deterministic for the compiled code; no reassociation, no approximate division or sqrt.
FASTMATH = {"contract"}


@njit(inline="always")
def _two_sum(a, b):
    """s = fl(a + b) and the exact error e = (a + b) - s (Knuth's TwoSum; no products, so
    FMA contraction leaves it exact)."""
    s = a + b
    bb = s - a
    e = (a - (s - bb)) + (b - bb)
    return s, e


@njit(inline="always")
def _image_separation(xi, yi, xj, yj, k, m, L, offset):
    """r_i - r_j - (k offset + m L, k L) for a pair across the periodic boundary, with the
    intermediate values (of size ~L) summed error-free: the plain sequence rounds
    q_i - q_j ~ L to ulp(L)/2 before the image is removed, an error that grows with the box;
    here the result is rounded once, to ulp(|r|)/2 (k offset and m L are exact for the
    |k|, |m| <= 1 of a pair within the cutoff)."""
    sy, ey1 = _two_sum(yi, -yj)
    sy, ey2 = _two_sum(sy, -k * L)
    ry = sy + (ey1 + ey2)
    sx, ex1 = _two_sum(xi, -xj)
    sx, ex2 = _two_sum(sx, -k * offset)
    sx, ex3 = _two_sum(sx, -m * L)
    rx = sx + ((ex1 + ex2) + ex3)
    return rx, ry


@lru_cache(maxsize=None)
def pair_kernel(static_key: tuple, fine: bool = False, observe: bool = True):
    """Compiled force kernel on pairs with stored periodic images (cached per combination).

    Signature ``kernel(q, v, dq, diam, gmass, L, offset, voffset, doffset, pi, pj, kimg, mimg,
    dsum, xi, touch, params, update, F, obs)``: as :func:`force_kernel`, with the image of j used
    for pair p given by the integers ``kimg[p]`` (boxes crossed in y) and ``mimg[p]`` (boxes
    crossed in x after the Lees–Edwards shift), r_ij = r_i - r_j - (k offset + m L, k L), as
    returned by :func:`pair_images`.  ``pi``, ``pj`` may be int32 or int64 and index whatever
    order the particle arrays are in.  For a pair without image (k = m = 0) r_ij is the plain
    difference; across the boundary it is summed error-free (:func:`_image_separation`), so
    the force round-off does not grow with the box side.

    With ``fine=True`` the kernel takes one more argument, ``lo`` (N, 2): the positions are the
    double-double sums q[:, :2] + lo (lo below ulp(q), kept by FIRE where F_Th lies below the
    force resolution k ulp(L) of double coordinates), and each separation adds
    lo_i - lo_j to the difference of the q, so r_ij is resolved to ulp(|r_ij|) whatever the
    box size.  Without ``fine`` the kernel is the same operations with lo left out.

    Parameters
    ----------
    static_key : tuple
        ``ContactModel.static_key``: the compile-time choices (normal law, tangential spring and
        its scaling, projection, slip, dissipation kind).
    fine : bool
        Take the low parts ``lo`` of double-double positions (above).
    observe : bool
        Accumulate the contact observables ``obs`` (energy, stress sums, contact count).  The
        integrators' loops, which never read them, use ``observe=False``: the forces are the
        same operations, bit for bit, and ``obs`` is left untouched.

    Returns
    -------
    numba.core.registry.CPUDispatcher
        The compiled kernel; it writes ``F`` and ``obs`` in place and returns nothing.
    """
    hertz, fric, tang_hertz, proj, slip, dashpot, drag = static_key

    @njit(fastmath=FASTMATH, boundscheck=False, nogil=True, error_model="numpy")
    def kernel_lo(q, v, dq, diam, gmass, L, offset, voffset, doffset,
                  pi, pj, kimg, mimg, dsum2, xi, touch, params, update, F, obs, lo):
        kn = params[0]
        kt = params[1]
        mu = params[2]
        eta = params[3]
        n = q.shape[0]
        for i in range(n):
            F[i, 0] = 0.0
            F[i, 1] = 0.0
            F[i, 2] = 0.0
        U = 0.0
        sxy = 0.0
        syx = 0.0
        ncont = 0
        for p in range(pi.shape[0]):
            i = pi[p]
            j = pj[p]
            k = float(kimg[p])
            if kimg[p] == 0 and mimg[p] == 0:
                # no image: one subtraction whose result is |r| < L/2, so its rounding error
                # is at most ulp(|r|)/2 whatever the size of the coordinates
                rx = q[i, 0] - q[j, 0]
                ry = q[i, 1] - q[j, 1]
            else:
                rx, ry = _image_separation(q[i, 0], q[i, 1], q[j, 0], q[j, 1], k,
                                           float(mimg[p]), L, offset)
            if fine:
                rx += lo[i, 0] - lo[j, 0]
                ry += lo[i, 1] - lo[j, 1]
            r2 = rx * rx + ry * ry
            dsum = dsum2[p]
            if r2 >= dsum * dsum:
                if fric and update and touch[p]:
                    touch[p] = 0
                    xi[p, 0] = 0.0
                    xi[p, 1] = 0.0
                continue
            r = np.sqrt(r2)
            nx = rx / r
            ny = ry / r
            xn = dsum - r
            sq = np.sqrt(xn)
            if hertz:
                fn = kn * xn * sq
                if observe:
                    U += 0.4 * kn * xn * xn * sq
            else:
                fn = kn * xn
                if observe:
                    U += 0.5 * kn * xn * xn
            fx = fn * nx
            fy = fn * ny
            vx = 0.0
            vy = 0.0
            vn = 0.0
            if dashpot:
                vx = v[i, 0] - v[j, 0] - k * voffset
                vy = v[i, 1] - v[j, 1]
                vn = vx * nx + vy * ny
                fx -= eta * vn * nx
                fy -= eta * vn * ny
            if fric:
                ux = ny
                uy = -nx
                dx = dq[i, 0] - dq[j, 0] - k * doffset
                dy = dq[i, 1] - dq[j, 1]
                dn = dx * nx + dy * ny
                dl = dq[i, 2] + dq[j, 2]
                ex = dx - dn * nx + ux * dl
                ey = dy - dn * ny + uy * dl
                if touch[p]:
                    ex += xi[p, 0]
                    ey += xi[p, 1]
                if proj:
                    en = ex * nx + ey * ny
                    ex -= en * nx
                    ey -= en * ny
                if tang_hertz:
                    kte = kt * sq
                else:
                    kte = kt
                ftx = -kte * ex
                fty = -kte * ey
                vtx = 0.0
                vty = 0.0
                if dashpot:
                    vl = v[i, 2] + v[j, 2]
                    vtx = vx - vn * nx + ux * vl
                    vty = vy - vn * ny + uy * vl
                    ftx -= eta * vtx
                    fty -= eta * vty
                if slip:
                    if dashpot:
                        fnmag = abs(fn - eta * vn)
                    else:
                        fnmag = fn
                    ft = np.sqrt(ftx * ftx + fty * fty)
                    if ft > mu * fnmag:
                        s = mu * fnmag / ft
                        ftx *= s
                        fty *= s
                        # spring length that reproduces the capped force
                        ex *= s
                        ey *= s
                        if dashpot and kte > 0.0:
                            ex += (s - 1.0) * eta * vtx / kte
                            ey += (s - 1.0) * eta * vty / kte
                if observe:
                    U += 0.5 * kte * (ex * ex + ey * ey)
                if update:
                    xi[p, 0] = ex
                    xi[p, 1] = ey
                    touch[p] = 1
                fx += ftx
                fy += fty
                # 2 T_ij / d_i = 2 T_ji / d_j = f_T . u  (Eq. 3.5)
                fl = ftx * ux + fty * uy
                F[i, 2] += fl
                F[j, 2] += fl
            F[i, 0] += fx
            F[i, 1] += fy
            F[j, 0] -= fx
            F[j, 1] -= fy
            if observe:
                sxy += fx * ry
                syx += fy * rx
                ncont += 1
        if drag:
            for i in range(n):
                F[i, 0] -= eta * gmass[i, 0] * v[i, 0]
                F[i, 1] -= eta * gmass[i, 1] * v[i, 1]
                F[i, 2] -= eta * gmass[i, 2] * v[i, 2]
        if observe:
            obs[0] = U
            obs[1] = sxy
            obs[2] = syx
            obs[3] = ncont

    if fine:
        return kernel_lo

    @njit(boundscheck=False, nogil=True)
    def kernel(q, v, dq, diam, gmass, L, offset, voffset, doffset,
               pi, pj, kimg, mimg, dsum2, xi, touch, params, update, F, obs):
        kernel_lo(q, v, dq, diam, gmass, L, offset, voffset, doffset,
                  pi, pj, kimg, mimg, dsum2, xi, touch, params, update, F, obs, _NO_LO)

    return kernel


_NO_LO = np.zeros((0, 2))


@njit(cache=True, boundscheck=False, nogil=True)
def pair_images(q, pi, pj, L, offset, kimg, mimg):
    """Fill ``kimg``, ``mimg`` (int32) with the minimum image of every pair at positions ``q``.

    The two-stage rounding of ``geometry.minimum_image``: k = floor(r^y / L + 1/2) boxes in y,
    then m = floor((r^x - k offset) / L + 1/2) in x.  For a pair closer than L/2 this is the
    unique image within L/2 (every other Lees–Edwards lattice vector is at least L long).

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped generalized coordinates [d].
    pi, pj : (P,) int ndarrays
        Pair indices.
    L : float
        Box side [d].
    offset : float
        Lees–Edwards image offset gamma L [d].
    kimg, mimg : (P,) int32 ndarrays
        Outputs: y and x image counts [dimensionless], written in place.
    """
    invL = 1.0 / L
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        rx = q[i, 0] - q[j, 0]
        ry = q[i, 1] - q[j, 1]
        k = np.floor(ry * invL + 0.5)
        ry -= k * L
        rx -= k * offset
        m = np.floor(rx * invL + 0.5)
        kimg[p] = np.int32(k)
        mimg[p] = np.int32(m)


@njit(cache=True, boundscheck=False, nogil=True)
def contact_distances(diam, pi, pj):
    """(d_i + d_j) / 2 of every pair [d] (stored with the pair list by the loops).

    Parameters
    ----------
    diam : (N,) ndarray
        Diameters [d].
    pi, pj : (P,) int ndarrays
        Pair indices.

    Returns
    -------
    (P,) ndarray
        Contact distances [d].
    """
    out = np.empty(pi.shape[0])
    for p in range(pi.shape[0]):
        out[p] = 0.5 * (diam[pi[p]] + diam[pj[p]])
    return out


@lru_cache(maxsize=None)
def force_kernel(static_key: tuple):
    """Compiled force kernel for ``ContactModel.static_key`` (cached per combination).

    Minimum images taken at the current positions (:func:`pair_images`), then
    :func:`pair_kernel`; the signature is the one of the module docstring.

    Parameters
    ----------
    static_key : tuple
        ``ContactModel.static_key`` (compile-time physics choices).

    Returns
    -------
    numba.core.registry.CPUDispatcher
        The compiled kernel; it writes ``F`` and ``obs`` in place and returns nothing.
    """
    pk = pair_kernel(static_key)

    @njit(boundscheck=False, nogil=True)
    def kernel(q, v, dq, diam, gmass, L, offset, voffset, doffset,
               pi, pj, xi, touch, params, update, F, obs):
        kimg = np.empty(pi.shape[0], np.int32)
        mimg = np.empty(pi.shape[0], np.int32)
        pair_images(q, pi, pj, L, offset, kimg, mimg)
        dsum = contact_distances(diam, pi, pj)
        pk(q, v, dq, diam, gmass, L, offset, voffset, doffset, pi, pj, kimg, mimg, dsum, xi,
           touch, params, update, F, obs)

    return kernel


@njit(cache=True)
def max_abs(F):
    """max_i,alpha |F_i^alpha| — the FB criterion |F~_i^alpha| < F_Th (Sec. 3.2).

    Parameters
    ----------
    F : (N, 3) ndarray
        Generalized force (F^x, F^y, 2T/d) [k_N d^{3/2} for Hertz, k_N d for Hooke].

    Returns
    -------
    float
        Largest absolute component [same units as F].
    """
    m = 0.0
    for i in range(F.shape[0]):
        for a in range(F.shape[1]):
            x = abs(F[i, a])
            if x > m:
                m = x
    return m
