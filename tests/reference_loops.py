"""The unfused velocity-Verlet and FIRE loops of commit b795f2a, verbatim.

Kept as the reference of the fused loops in ``thesis_repro.kernel.integrate`` (by default both call
the package's force kernel, ``thesis_repro.kernel.forces``): ``tests/test_integrate.py`` asserts that
the package's loops reproduce these bit for bit (same floating-point operations in the same
order, whatever order the loops keep the particle data in),
and ``tests/benchmarks/test_kernel_speed.py`` times both in one run.  Tests and benchmarks only.

Same signatures as the package's ``_vv_loop(static_key)`` / ``_fire_loop(static_key)`` of
that commit.

:func:`reference_force_kernel` freezes the force kernel of commit 84b91da (before the stored
pair images, the cell-ordered particle data and FMA contraction); ``frozen=True`` makes the
reference loops call it instead of the package's kernel, so that the package's loops can be
compared with the complete former code path (to round-off: contraction changes roundings).
"""
from functools import lru_cache

import numpy as np
from numba import njit

from thesis_repro.kernel.forces import force_kernel, max_abs
from thesis_repro.kernel.neighbors import needs_rebuild, rebuild_pairs


@lru_cache(maxsize=None)
def reference_vv_loop(static_key, frozen=False):
    """Unfused velocity-Verlet loop (verbatim): three passes and a separate skin check."""
    kernel = reference_force_kernel(static_key) if frozen else force_kernel(static_key)

    @njit(nogil=True)
    def loop(q, v, acc, F, diam, gmass, L, gamma, gdot, dt, nsteps,
             pi, pj, xi, touch, params, qref, gref, skin, obs, traj, every):
        n = q.shape[0]
        Q = np.empty_like(v)
        dq = np.empty_like(v)
        nreb = 0
        rec = 0
        for s in range(nsteps):
            for i in range(n):
                for a in range(3):
                    Q[i, a] = v[i, a] + 0.5 * dt * acc[i, a]     # Eq. (2.43)
                    dq[i, a] = dt * Q[i, a]
                    q[i, a] += dq[i, a]                           # Eq. (2.42)
            gamma += gdot * dt
            if needs_rebuild(q, qref, L, gamma, gref, skin):
                pi, pj, xi, touch = rebuild_pairs(q, diam, L, gamma * L, skin, pi, pj, xi, touch)
                for i in range(n):
                    qref[i, 0] = q[i, 0]
                    qref[i, 1] = q[i, 1]
                gref = gamma
                nreb += 1
            kernel(q, Q, dq, diam, gmass, L, gamma * L, gdot * L, gdot * L * dt,
                   pi, pj, xi, touch, params, True, F, obs)
            for i in range(n):
                for a in range(3):
                    acc[i, a] = F[i, a] / gmass[i, a]
                    v[i, a] = Q[i, a] + 0.5 * dt * acc[i, a]      # Eq. (2.44)
            if every > 0 and (s + 1) % every == 0:
                for i in range(n):
                    for a in range(3):
                        traj[rec, 0, i, a] = q[i, a]
                        traj[rec, 1, i, a] = v[i, a]
                rec += 1
        return gamma, pi, pj, xi, touch, gref, nreb

    return loop



@lru_cache(maxsize=None)
def reference_fire_loop(static_key, frozen=False):
    """Unfused FIRE loop (verbatim) on double positions: the package's loop's arguments for
    positions finer than a double (``lo``, ``fine``, ``fine_below``) are taken and ignored, and
    it reports that it did not use them (the comparisons run where the package's loop does not
    either: F_Th above its FINE_NEEDED_ULPS k ulp(max |q|))."""
    kernel = reference_force_kernel(static_key) if frozen else force_kernel(static_key)

    @njit(nogil=True)
    def loop(q, F, diam, gmass, L, gamma, pi, pj, xi, touch, params, qref, gref, skin,
             tol, maxiter, dt0, dtmax, finc, fdec, fchi, chi0, nmin, obs, lo, fine, fine_below):
        n = q.shape[0]
        v = np.zeros_like(q)
        dq = np.empty_like(q)
        zero = np.zeros_like(q)
        offset = gamma * L
        # force at the start, history touched with a zero increment (resets opened contacts)
        kernel(q, zero, zero, diam, gmass, L, offset, 0.0, 0.0, pi, pj, xi, touch, params,
               True, F, obs)
        dt = dt0
        chi = chi0
        npos = 0
        it = 0
        fmax = max_abs(F)
        while it < maxiter and not (fmax < tol):
            it += 1
            for i in range(n):
                for a in range(3):
                    v[i, a] += 0.5 * dt * F[i, a] / gmass[i, a]   # (2.18)-(2.19), first half
                    dq[i, a] = dt * v[i, a]
                    q[i, a] += dq[i, a]
            if needs_rebuild(q, qref, L, gamma, gref, skin):
                pi, pj, xi, touch = rebuild_pairs(q, diam, L, offset, skin, pi, pj, xi, touch)
                for i in range(n):
                    qref[i, 0] = q[i, 0]
                    qref[i, 1] = q[i, 1]
                gref = gamma
            kernel(q, zero, dq, diam, gmass, L, offset, 0.0, 0.0, pi, pj, xi, touch, params,
                   True, F, obs)
            P = 0.0
            vv = 0.0
            ff = 0.0
            for i in range(n):
                for a in range(3):
                    v[i, a] += 0.5 * dt * F[i, a] / gmass[i, a]
                    P += F[i, a] * v[i, a]
                    vv += v[i, a] * v[i, a]
                    ff += F[i, a] * F[i, a]
            fmax = max_abs(F)
            if P > 0.0:
                # erratum of SPEC §2: mix toward the force direction
                if ff > 0.0:
                    scale = chi * np.sqrt(vv / ff)
                    for i in range(n):
                        for a in range(3):
                            v[i, a] = (1.0 - chi) * v[i, a] + scale * F[i, a]
                npos += 1
                if npos > nmin:
                    dt = min(dt * finc, dtmax)
                    chi *= fchi
            else:
                for i in range(n):
                    for a in range(3):
                        v[i, a] = 0.0
                chi = chi0
                dt *= fdec
                npos = 0
        return it, fmax, pi, pj, xi, touch, gref, False

    return loop


@lru_cache(maxsize=None)
def reference_force_kernel(static_key: tuple):
    """The force kernel of commit 84b91da, verbatim: minimum image by floor() for every pair at
    every call, IEEE arithmetic without contraction, the caller's particle order."""
    hertz, fric, tang_hertz, proj, slip, dashpot, drag = static_key

    @njit(fastmath=False, boundscheck=False, nogil=True)
    def kernel(q, v, dq, diam, gmass, L, offset, voffset, doffset,
               pi, pj, xi, touch, params, update, F, obs):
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
        invL = 1.0 / L
        for p in range(pi.shape[0]):
            i = pi[p]
            j = pj[p]
            rx = q[i, 0] - q[j, 0]
            ry = q[i, 1] - q[j, 1]
            k = np.floor(ry * invL + 0.5)
            ry -= k * L
            rx -= k * offset
            rx -= L * np.floor(rx * invL + 0.5)
            r2 = rx * rx + ry * ry
            dsum = 0.5 * (diam[i] + diam[j])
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
                U += 0.4 * kn * xn * xn * sq
            else:
                fn = kn * xn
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
            sxy += fx * ry
            syx += fy * rx
            ncont += 1
        if drag:
            for i in range(n):
                F[i, 0] -= eta * gmass[i, 0] * v[i, 0]
                F[i, 1] -= eta * gmass[i, 1] * v[i, 1]
                F[i, 2] -= eta * gmass[i, 2] * v[i, 2]
        obs[0] = U
        obs[1] = sxy
        obs[2] = syx
        obs[3] = ncont

    return kernel
