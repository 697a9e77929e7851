"""Session-1 (commit b795f2a) velocity-Verlet loop and FIRE loop, verbatim.

Kept as the reference of the fused loops in ``thesis_repro.integrate`` (the force kernel is
unchanged since that commit, so both call ``thesis_repro.forces.force_kernel``):
``tests/test_integrate.py`` asserts that the
package's loops reproduce these bit for bit (same floating-point operations in the same order),
and ``tests/benchmarks/test_kernel_speed.py`` times both in one run.  Tests and benchmarks only.

Same signatures as the package's ``_vv_loop(static_key)`` / ``_fire_loop(static_key)`` of
that commit.
"""
from functools import lru_cache

import numpy as np
from numba import njit

from thesis_repro.forces import force_kernel, max_abs
from thesis_repro.neighbors import needs_rebuild, rebuild_pairs


@lru_cache(maxsize=None)
def reference_vv_loop(static_key):
    """Session-1 velocity-Verlet loop (verbatim): three passes and a separate skin check."""
    kernel = force_kernel(static_key)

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
def reference_fire_loop(static_key):
    """Session-1 FIRE loop (verbatim)."""
    kernel = force_kernel(static_key)

    @njit(nogil=True)
    def loop(q, F, diam, gmass, L, gamma, pi, pj, xi, touch, params, qref, gref, skin,
             tol, maxiter, dt0, dtmax, finc, fdec, fchi, chi0, nmin, obs):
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
        return it, fmax, pi, pj, xi, touch, gref

    return loop

