"""Fast relaxers to the force-balanced state |F~_i^alpha| < F_Th (Sec. 2.3.2, SPEC §2).

* ``"damped"`` — the thesis's damped dynamics (velocity Verlet with drag, dt = 0.01 t0;
  :func:`thesis_repro.protocols.prepare.relax_damped`).  Converges at a rate ~ lambda_min / eta_D.
* ``"fire"`` — FIRE with tangential history (:func:`thesis_repro.kernel.integrate.fire`).
* ``"newton"`` — :func:`newton_polish`: Newton iterations with the exact sparse kernel
  Jacobian J = -dF~/dq of :func:`thesis_repro.analysis.matrices.jacobian` (which equals the Hessian of
  Eq. 4.20 plus the history terms); each Newton displacement is applied through
  ``evaluate_forces(..., dq=step, update=True)``, i.e. with the kernel's own tangential-history
  increment rule, exactly as a relaxation step of FIRE or of the dynamics would be.
* ``"fire+newton"`` — FIRE down to ``switch_tol`` and Newton from there (the default of the AQS
  driver).  If Newton fails (residual not decreasing, a step larger than ``max_step`` or the
  iteration cap) the state is restored and FIRE finishes the job, so the result is always an FB
  state of the FIRE basin.

Frictionless preparation path (Sec. 2.3.1): :func:`relax_frictionless` relaxes one compression
increment, either with the thesis's FIRE (``"fire"``) or with ``"fire+newton"`` (harmonic FIRE
below jamming for Hertz, FIRE to 1e-6 and :func:`newton_frictionless` above, FIRE fallback);
measured costs and the ensemble comparison with the thesis's FIRE in docs/relaxer-speed.md.

Rigid translation: F~ depends on the relative positions r_ij and on xi_T only, and a uniform
translation of all grains changes neither (dr_ij = 0, so the kernel adds nothing to xi_T), so the
FB state is defined up to a global translation (an exact zero mode, C21).  Damped dynamics and
Newton keep sum_i m_i q_i fixed; FIRE's mixing v <- (1 - a) v + a |v| F^ changes sum_i m_i v_i
(sum_i m_i F_i != 0 for bidisperse masses), so FIRE states differ from them by a translation
(measured ~3e-7 d after one 1e-4 strain step at N = 128), which carries no physics; comparisons of
FB states remove it (the mass-weighted mean displacement).

Path dependence: the tangential history is the integral of the tangential relative displacement
along the relaxation path (Eq. 4.10); it is not a state function.  Different relaxers therefore
reach FB states that differ at second order in the relaxation displacement (and contacts closing
during a long Newton step receive the whole step's tangential displacement).  The benchmark
tests/benchmarks/test_aqs_speed.py measures max |Delta q| and |Delta sigma| between them.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from thesis_repro.analysis.contacts import _check_model, active_dofs, contact_geometry
from thesis_repro.analysis.matrices import assemble, contact_matrices, pressure
from thesis_repro.analysis.rigidity import PinnedFactor, _pinned
from thesis_repro.kernel.integrate import (
    FireParams, RelaxStatus, evaluate_forces, fire, _check_count, _check_dt)
from thesis_repro.kernel.model import ContactModel
from thesis_repro.protocols.prepare import relax_damped

METHODS = ("damped", "fire", "newton", "fire+newton")

__all__ = ["METHODS", "PREP_METHODS", "NewtonCache", "stiffness_dt_max", "newton_polish",
           "relax_to_fb", "newton_frictionless", "relax_frictionless", "ENSEMBLE_PHIS", "snapshot_record",
           "ensemble_record", "compare_ensembles"]


def _residual(packing, model):
    F, _ = evaluate_forces(packing, model, v=np.zeros_like(packing.v), update=False)
    return F, float(np.max(np.abs(F))) if F.size else 0.0


def _active(packing, model, geom=None):
    return active_dofs(packing, model, geometry=geom)


def newton_polish(packing, model: ContactModel, tol: float, *, max_iter: int = 20,
                  max_step: float = 1e-2) -> RelaxStatus:
    """Newton iterations J delta = F~ with the exact sparse kernel Jacobian, in place.

    J = -dF~/dq is :func:`thesis_repro.analysis.matrices.jacobian` (the Hessian of Eq. 4.20 plus
    the tangential-history terms) on the active coordinates, with x and y of the first active
    grain pinned; each step is applied through the kernel's tangential-history increment rule
    and has its mass-weighted mean translation removed (sum_i m_i q_i unchanged).  The polish
    fails when a grain without contacts carries a force >= ``tol``, the Jacobian is exactly
    singular, a step exceeds ``max_step``, the residual does not decrease, or the cap is hit.

    Parameters
    ----------
    packing : Packing
        State relaxed in place; velocities are zero on exit.  Restored to the input when the
        polish fails.
    model : ContactModel
        Force law (frictional or frictionless).
    tol : float
        F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke], > 0.
    max_iter : int
        Cap on Newton iterations (>= 1).
    max_step : float
        Largest allowed |delta q| component [d]; a larger step means the linearization is not
        trustworthy (e.g. an instability) and the polish gives up.

    Returns
    -------
    RelaxStatus
        ``converged`` False when the residual did not drop below ``tol``; on failure the state is
        restored to the input (so the caller can fall back to FIRE).  ``jacobian_factor``
        (attribute): the factorization of the last iteration's pinned Jacobian
        (:class:`thesis_repro.analysis.rigidity.PinnedFactor`), None on failure or when no
        iteration was needed.
    """
    tol = _check_dt(tol, "tol")
    max_iter = _check_count("max_iter", max_iter, 1)
    _check_model(model)
    from thesis_repro.kernel.guards import check_packing
    check_packing(packing)
    backup = packing.copy()
    F, res = _residual(packing, model)
    it = 0
    n = packing.n
    ok = True
    factor = None
    while res >= tol and it < max_iter:
        it += 1
        g = contact_geometry(packing, model)
        K = contact_matrices(g, model, "jacobian")
        dofs = _active(packing, model, geom=g)
        b = F.ravel()
        if np.abs(np.delete(b, dofs)).max(initial=0.0) >= tol:
            ok = False          # a force on a grain without contacts cannot be Newton-solved
            break
        # translations: pin x, y of the first active grain (Sum F = 0 makes the system
        # consistent); the pinned active block is assembled directly (no 3N matrix)
        pin, keep = _pinned(dofs)
        index = np.full(3 * n, -1, np.int64)
        index[dofs[keep]] = np.arange(keep.size)
        Jk = assemble(g, K, n, index=index, size=keep.size, fmt="csc")
        try:
            factor = PinnedFactor(Jk, dofs, pin, keep)
            dk = factor.solve(b[dofs])[keep]
        except RuntimeError:        # exactly singular
            factor = None
            ok = False
            break
        if not np.all(np.isfinite(dk)) or np.abs(dk).max(initial=0.0) > max_step:
            ok = False
            break
        step = np.zeros(3 * n)
        step[dofs[keep]] = dk
        step = step.reshape(n, 3)
        # remove the rigid translation picked by the pin: keep sum_i m_i q_i fixed, as the damped
        # dynamics does (sum_i F_i = 0 conserves sum_i m_i v_i = 0; FIRE's velocity mixing does
        # not, see the module docstring)
        step[:, :2] -= (packing.mass @ step[:, :2]) / packing.mass.sum()
        packing.q += step
        evaluate_forces(packing, model, v=np.zeros_like(packing.v), dq=step, update=True)
        F, new = _residual(packing, model)
        if not (new < res or new < tol):
            ok = False
            break
        res = new
    packing.v[:] = 0.0
    st = RelaxStatus(bool(ok and res < tol), it, res, tol, "Newton")
    if not st.converged:
        _restore(packing, backup)
        factor = None
    # the LU of the last Newton iteration: the Jacobian of a state within one Newton step of
    # the result, an approximate inverse for the theory-g solve there (aqs.analyze_state)
    st.jacobian_factor = factor
    return st


def _restore(packing, backup):
    packing.q[:] = backup.q
    packing.v[:] = backup.v
    packing.gamma = backup.gamma
    packing.L = backup.L
    packing.contacts = backup.contacts


def relax_to_fb(packing, model: ContactModel, tol: float, *, method: str = "fire+newton",
                switch_tol: float = 1e-9, fire_max_iter: int = 10_000_000,
                damped_max_steps: int = 50_000_000) -> RelaxStatus:
    """Relax ``packing`` in place to |F~_i^alpha| < tol with the chosen relaxer (module doc).

    Parameters
    ----------
    packing : Packing
        State relaxed in place.
    model : ContactModel
        Force law (frictional or frictionless).
    tol : float
        F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke], > 0 (Sec. 2.3.2).
    method : {"damped", "fire", "newton", "fire+newton"}
        "damped": :func:`thesis_repro.protocols.prepare.relax_damped`; "fire": FIRE to ``tol``;
        "newton": :func:`newton_polish` (default caps) from the input state, FIRE to ``tol``
        if it fails; "fire+newton": FIRE to max(``tol``, ``switch_tol``), then
        :func:`newton_polish`, FIRE to ``tol`` if it fails.
    switch_tol : float
        Residual [same units as ``tol``] at which "fire+newton" hands over from FIRE to Newton;
        > 0 (checked for every method, used by "fire+newton" only).
    fire_max_iter : int
        Iteration cap of each FIRE run (the main one and the one after a failed Newton).
    damped_max_steps : int
        Step cap of the damped dynamics ("damped" only).

    Returns
    -------
    RelaxStatus
        ``method`` names the relaxer(s) that produced the final state, e.g. "FIRE+Newton" or
        "FIRE (Newton failed)".  ``iterations`` adds the stages' iterations: FIRE's and
        Newton's after a successful "fire+newton", Newton's and FIRE's after a failed
        "newton", the two FIRE runs' after a failed Newton of "fire+newton".  After a
        successful Newton it carries ``jacobian_factor`` (see :func:`newton_polish`).

    Raises
    ------
    ValueError
        If ``method`` is not one of :data:`METHODS`, or ``tol`` or ``switch_tol`` is not > 0.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    tol, switch_tol = _check_dt(tol, "tol"), _check_dt(switch_tol, "switch_tol")
    if method == "damped":
        return relax_damped(packing, model, tol, max_steps=damped_max_steps)
    if method == "fire":
        return fire(packing, model, tol, max_iter=fire_max_iter)
    if method == "newton":
        st = newton_polish(packing, model, tol)
        if st.converged:
            return st
        st2 = fire(packing, model, tol, max_iter=fire_max_iter)
        return RelaxStatus(st2.converged, st.iterations + st2.iterations, st2.residual, tol,
                           "FIRE (Newton failed)")
    # fire+newton
    st1 = fire(packing, model, max(tol, switch_tol), max_iter=fire_max_iter)
    if not st1.converged or st1.residual < tol:
        return st1
    st2 = newton_polish(packing, model, tol)
    if st2.converged:
        out = RelaxStatus(True, st1.iterations + st2.iterations, st2.residual, tol,
                          "FIRE+Newton")
        out.jacobian_factor = st2.jacobian_factor
        return out
    st3 = fire(packing, model, tol, max_iter=fire_max_iter)
    return RelaxStatus(st3.converged, st1.iterations + st3.iterations, st3.residual, tol,
                       "FIRE (Newton failed)")


# --- frictionless relaxation of the preparation path (Sec. 2.3.1) ---------------------------------

#: Relaxers of the frictionless compression path: "fire" is the thesis's FIRE (Sec. 2.3.1) to
#: F_Th after every increment; "fire+newton" is :func:`relax_frictionless`.
PREP_METHODS = ("fire", "fire+newton")


def _frictionless_system(packing, model, z_th=2, eps=1e-10, g=None):
    """Modified Newton matrix K on the translations of all grains, one backbone grain pinned.

    Backbone contacts (both grains non-rattlers after iterated removal with Z_Th, App. D.1) carry
    the exact Hessian block -dF/dr = k' n n^T - (f_N / r) P of the frictionless potential
    (Eq. 4.20 with k_T = 0; k' = d f_N / d xi_N).  A contact with a rattler gets the *secant*
    stiffness f_N / xi_N along n and no prestress term: at force balance such a contact is open
    (a grain with Z <= 2 cannot balance non-zero contact forces in general position), so the
    secant step closes its overlap in one step for Hertz as for Hooke (the tangent stiffness of
    Hertz would reduce xi_N only by a factor 3 per step), and the negative tangential stiffness
    -f_N / r of a compressed contact on a free grain is left out.  ``eps`` I on the coordinates
    of rattlers (grains without contacts included: their force is zero, so is their step) makes
    their zero-force directions solvable with a zero step.  K differs from the true Hessian only
    on rattler contacts, so the fixed point of q <- q + K^{-1} F is F = 0 all the same.  The
    global translation (a zero mode of K) is fixed by pinning x and y of the first backbone
    grain: K is assembled directly on the other 2N - 2 coordinates (no slicing), so its size,
    and the meaning of its rows, do not depend on the contact network (a factorization can be
    reused as an approximate inverse after contacts change).

    Parameters
    ----------
    g : dict, optional
        :func:`thesis_repro.analysis.contacts.contact_geometry` of the packing, if already computed.

    Returns
    -------
    Kk : scipy.sparse.csc_matrix or None
        K on the coordinates ``keep`` [model force units / d]; None when there is no backbone.
    keep : ndarray of int or None
        Flat coordinates 2 i + alpha (alpha = 0: x, 1: y) of ``Kk``'s rows, all but the pinned.
    """
    from thesis_repro.analysis.rattlers import find_rattlers
    if g is None:
        g = contact_geometry(packing, model)
    n = packing.n
    i, j = g.i, g.j
    if i.size == 0:
        return None, None
    rat = find_rattlers(packing, z_th).rattler
    bb = np.flatnonzero(~rat)
    if bb.size == 0:
        return None, None
    keep = np.concatenate([np.arange(2 * bb[0]), np.arange(2 * bb[0] + 2, 2 * n)])
    loc = np.full(2 * n, -1, np.int64)          # flat coordinate -> row of Kk (-1: pinned)
    loc[keep] = np.arange(keep.size)
    nx, ny, r, xn = g.n[:, 0], g.n[:, 1], g.r, g.xn
    kn = model.kn
    if model.normal == "hertz":
        sq = np.sqrt(xn)
        fn, kp, ks = kn * xn * sq, 1.5 * kn * sq, kn * sq
    else:
        fn, kp, ks = kn * xn, np.full_like(xn, kn), np.full_like(xn, kn)
    soft = rat[i] | rat[j]
    k_n = np.where(soft, ks, kp)
    pre = np.where(soft, 0.0, fn / r)
    # block B = k_n n n^T - pre (1 - n n^T): K_ii += B, K_jj += B, K_ij = K_ji = -B
    bxx = k_n * nx * nx - pre * (1 - nx * nx)
    byy = k_n * ny * ny - pre * (1 - ny * ny)
    bxy = (k_n + pre) * nx * ny
    ix, iy, jx, jy = loc[2 * i], loc[2 * i + 1], loc[2 * j], loc[2 * j + 1]
    rows = np.concatenate([ix, iy, ix, iy, jx, jy, jx, jy, ix, iy, ix, iy, jx, jy, jx, jy])
    cols = np.concatenate([ix, iy, iy, ix, jx, jy, jy, jx, jx, jy, jy, jx, ix, iy, iy, ix])
    vals = np.concatenate([bxx, byy, bxy, bxy, bxx, byy, bxy, bxy,
                           -bxx, -byy, -bxy, -bxy, -bxx, -byy, -bxy, -bxy])
    rd = loc[np.repeat(2 * np.flatnonzero(rat), 2) + np.tile([0, 1], int(rat.sum()))]
    ok = (rows >= 0) & (cols >= 0)
    Kk = sp.csc_matrix((np.concatenate([vals[ok], np.full(rd.size, eps)]),
                        (np.concatenate([rows[ok], rd]), np.concatenate([cols[ok], rd]))),
                       shape=(keep.size, keep.size))
    return Kk, keep


class NewtonCache:
    """The last sparse LU of :func:`newton_frictionless` (of K without Levenberg-Marquardt
    shift), reused across its iterations and across the increments of one compression path as
    the approximate inverse of chord steps q <- q + K_old^{-1} F.

    Any fixed approximate inverse has the fixed point F = 0, so a chord step changes the rate
    of convergence, not the criterion of the result; a chord step is kept only if it lowers
    max |F| by a set factor.
    """

    def __init__(self):
        self.lu = None
        self.keep = None
        self.n = -1

    def clear(self):
        """Forget the cached LU: the next iteration of :func:`newton_frictionless` factors a
        fresh K."""
        self.lu, self.keep, self.n = None, None, -1


def newton_frictionless(packing, model: ContactModel, tol: float, *, max_iter: int = 30,
                        max_step: float = 1e-2, z_th: int = 2,
                        max_halvings: int = 8, max_lm: int = 4,
                        mu0: float = 1e-8, cache: NewtonCache | None = None,
                        chord_rate: float = 0.25, max_slow: int = 4) -> RelaxStatus:
    """Modified Newton iterations K delta = F on the frictionless potential, in place.

    K is :func:`_frictionless_system` (exact Hessian on backbone contacts, secant stiffness on
    rattler contacts), factored by SuperLU in symmetric mode
    (:func:`thesis_repro.analysis.rigidity.splu_symmetric`).  The global translation (a zero
    mode) is fixed by pinning one backbone grain and then removed from the step (sum_i m_i q_i
    unchanged).  A step is accepted if it lowers max |F| or the elastic energy; otherwise, or
    when the linear solve is singular, a step exceeds ``max_step`` [d], or the cap is hit,
    ``converged`` is False and the state is the last accepted one if its residual is below the
    initial one, else the input state (the caller then continues with FIRE).  A step that lowers
    neither is halved, at most ``max_halvings`` times (backtracking line search).  Near marginal
    jamming the backbone can be nearly floppy (huge or non-descent Newton steps): a failed step
    is retried with K + mu <K_ii> I (Levenberg-Marquardt), mu = ``mu0`` and then 100 times
    larger, at most ``max_lm`` times; mu is lowered tenfold after each accepted step.  After
    ``max_slow`` consecutive accepted steps that do not halve max |F| the iteration stops as
    stalled (near marginal jamming a contact can open and close in turn; measured at N = 1024,
    phi = 0.861: 30 iterations at max |F| ~ 2e-6 before the cap).

    With a ``cache``, each iteration first tries a chord step with the cached LU (of K at an
    earlier iteration or increment: the same 2N - 2 coordinates whatever the contacts): it is
    kept if it lowers max |F| by at least the factor ``chord_rate`` (or below ``tol``), else
    undone and a fresh K is factored.

    Parameters
    ----------
    packing : Packing
        Frictionless state; its translations are relaxed in place (rotations untouched),
        velocities are zero on exit.
    model : ContactModel
        Frictionless force law (k_T = 0), Hertz or Hooke normal.
    tol : float
        F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke], > 0.
    max_iter : int
        Cap on Newton iterations (>= 1), chord steps included.
    max_step : float
        Largest allowed |delta| component [d].
    z_th : int
        Rattler threshold Z_Th of the iterated removal (frictionless disks: 2).
    max_halvings : int
        Cap on the halvings of one step in the backtracking line search.
    max_lm : int
        Cap on the Levenberg-Marquardt retries of one iteration after its first attempt fails
        (shift mu = ``mu0``, then 100 times the previous one).
    mu0 : float
        First and smallest non-zero Levenberg-Marquardt shift mu [dimensionless], relative to
        the mean |K_ii|.
    cache : NewtonCache, optional
        Factorization kept between calls (updated in place).
    chord_rate : float
        Smallest reduction of max |F| that keeps a chord step, in (0, 1).
    max_slow : int
        Consecutive accepted steps without halving max |F| after which Newton gives up (>= 1).

    Returns
    -------
    RelaxStatus
        ``iterations`` counts Newton and chord steps; ``factorizations`` (attribute) the LUs.
        On failure ``method`` says why, e.g. "Newton (frictionless): no backbone".

    Raises
    ------
    ValueError
        If ``tol`` is not > 0, ``max_iter`` or ``max_slow`` < 1, ``chord_rate`` outside
        (0, 1), or ``model`` is frictional.
    """
    from thesis_repro.analysis.rigidity import splu_symmetric
    tol = _check_dt(tol, "tol")
    max_iter = _check_count("max_iter", max_iter, 1)
    if model.frictional:
        raise ValueError("newton_frictionless needs a frictionless model (kt = 0)")
    max_slow = _check_count("max_slow", max_slow, 1)
    if not 0 < chord_rate < 1:
        raise ValueError(f"chord_rate must lie in (0, 1), got {chord_rate}")
    backup = packing.copy()
    v0 = np.zeros_like(packing.v)
    F, obs = evaluate_forces(packing, model, v=v0, update=False)
    res, en = float(np.abs(F).max()), obs["energy"]
    res0 = res
    it = 0
    nlu = 0
    ok = True
    why = ""
    mu = 0.0
    slow = 0
    mass = packing.mass
    mtot = mass.sum()

    def full_step(keep, dk):
        d2 = np.zeros(2 * packing.n)
        d2[keep] = dk
        step = d2.reshape(-1, 2)
        return step - (mass @ step) / mtot

    while res >= tol and it < max_iter:
        it += 1
        if cache is not None and cache.lu is not None and cache.n == packing.n:
            dk = cache.lu.solve(F[:, :2].ravel()[cache.keep])
            if np.all(np.isfinite(dk)) and np.abs(dk).max(initial=0.0) <= max_step:
                q0 = packing.q[:, :2].copy()
                packing.q[:, :2] = q0 + full_step(cache.keep, dk)
                F2, obs2 = evaluate_forces(packing, model, v=v0, update=False)
                new = float(np.abs(F2).max())
                if new < chord_rate * res or new < tol:
                    F, res, en = F2, new, obs2["energy"]
                    continue
                packing.q[:, :2] = q0
        Kk, keep = _frictionless_system(packing, model, z_th)
        if keep is None:
            ok, why = False, "no backbone"
            break
        b = F[:, :2].ravel()[keep]
        scale = float(np.abs(Kk.diagonal()).mean()) if Kk.shape[0] else 1.0
        accepted = False
        for _lm in range(max_lm + 1):
            # Levenberg-Marquardt: (K + mu I) delta = F; mu = 0 is Newton, a large mu a short
            # step along F.  Raised by 100 after a failed step, lowered by 10 after a good one.
            A = Kk if mu == 0.0 else (Kk + (mu * scale) * sp.identity(Kk.shape[0], format="csc"))
            try:
                lu = splu_symmetric(A)
                nlu += 1
                dk = lu.solve(b)
            except RuntimeError:
                why = "singular"
                mu = max(100.0 * mu, mu0)
                continue
            if not np.all(np.isfinite(dk)) or np.abs(dk).max(initial=0.0) > max_step:
                why = f"step {np.abs(dk).max(initial=0.0):.1e} > max_step"
                mu = max(100.0 * mu, mu0)
                continue
            step = full_step(keep, dk)
            # backtracking: contacts that open or close within the step (the force law is not
            # smooth at xi_N = 0) can make the full step overshoot
            q0 = packing.q[:, :2].copy()
            for _ in range(max_halvings + 1):
                packing.q[:, :2] = q0 + step
                F, obs = evaluate_forces(packing, model, v=v0, update=False)
                new, enew = float(np.abs(F).max()), obs["energy"]
                if new < res or enew < en or new < tol:
                    accepted = True
                    break
                step *= 0.5
            if accepted:
                if cache is not None and mu == 0.0:
                    cache.lu, cache.keep, cache.n = lu, keep, packing.n
                mu = 0.0 if mu <= mu0 else mu / 10.0
                break
            packing.q[:, :2] = q0
            F, obs = evaluate_forces(packing, model, v=v0, update=False)
            why = f"no decrease from {res:.1e} in {max_halvings} halvings"
            mu = max(100.0 * mu, mu0)
        if not accepted:
            ok = False
            break
        # stalled (e.g. a contact opening and closing in turn): give up early for FIRE
        slow = slow + 1 if new > 0.5 * res else 0
        res, en = new, enew
        if slow >= max_slow:
            ok, why = False, f"stalled at {res:.1e}"
            break
    packing.v[:] = 0.0
    if ok and res >= tol:
        why = "iteration cap"
    st = RelaxStatus(bool(ok and res < tol), it, res, tol,
                     "Newton (frictionless)" + ("" if ok and res < tol else f": {why}"))
    st.factorizations = nlu
    if not st.converged and not res < res0:
        _restore(packing, backup)
    return st


def stiffness_dt_max(packing, model: ContactModel, *, floor: float = 0.1, cap: float = 10.0,
                     safety: float = 0.5) -> float:
    """Largest FIRE time step for the packing's present contact stiffness [t0].

    Velocity Verlet is stable for dt < 2 / omega_max.  omega_max^2 is bounded (Gershgorin) by
    the largest row sum of |M^{-1} K| on the translations, K the frictionless Hessian: a
    contact of normal stiffness k' = df_N/dxi_N (Eq. 3.3) and prestress f_N / r adds at most
    (1 + sqrt 2)/2 (k' + f_N / r) to each of the four rows of its grains, so

        omega_max^2 <= max_i (1 + sqrt 2) sum_j (k'_ij + f_N,ij / r_ij) / m_i .

    For Hertz contacts k' = (3/2) k_N xi_N^{1/2} vanishes with the overlap, so near jamming
    (overlaps ~ 1e-5 d) the thesis's dt_max = 0.1 t0 is ~ 40 times below the stability limit
    and FIRE needs ~ 1e6 iterations to close the last overlaps (measured at N = 1024,
    phi = 0.8382: 1.48e6 iterations; 35,923 with dt_max = 4 t0, the bound below).  The time
    step returned is ``safety`` times that bound, clipped to [``floor``, ``cap``].

    Parameters
    ----------
    packing : Packing
        The state whose contacts set the stiffness.
    model : ContactModel
        Frictionless force law (k_T = 0).
    floor : float
        Smallest value returned [t0] (the thesis's dt_max).
    cap : float
        Largest value returned [t0] (a packing without contacts).
    safety : float
        Fraction of the stability bound, in (0, 1].

    Returns
    -------
    float
        dt_max [t0].
    """
    if not 0 < safety <= 1:
        raise ValueError(f"safety must lie in (0, 1], got {safety}")
    g = contact_geometry(packing, model)
    if g.i.size == 0:
        return float(cap)
    k = np.abs(g.dfn) + np.abs(g.fn) / g.r
    s = np.bincount(g.i, k, packing.n) + np.bincount(g.j, k, packing.n)
    w2 = float(((1.0 + np.sqrt(2.0)) * s / packing.mass).max())
    dt = safety * 2.0 / np.sqrt(w2) if w2 > 0 else cap
    return float(min(cap, max(floor, dt)))


def _fire_scaled(packing, model, tol, params, max_iter, chunk):
    """FIRE with dt_max = :func:`stiffness_dt_max` (at least ``params.dt_max``), re-estimated
    (and FIRE restarted) every ``chunk`` iterations as the overlaps change."""
    done = 0
    while True:
        dt = stiffness_dt_max(packing, model, floor=params.dt_max)
        par = dataclasses.replace(params, dt_max=dt)
        st = fire(packing, model, tol, max_iter=min(chunk, max_iter - done), params=par)
        done += st.iterations
        if st.converged or done >= max_iter:
            return RelaxStatus(st.converged, done, st.residual, tol, st.method)


def _surrogate_stage(packing, model, tol, max_iter, chunk, params):
    """Harmonic FIRE for a Hertz packing (see :func:`relax_frictionless`); returns the
    iterations and the Hertz residual reached."""
    sur = ContactModel(normal="hooke", kn=model.kn)
    # harmonic force ~ k_N xi_N, Hertz force k_N xi_N^{3/2}: a harmonic residual a tenth of
    # k_N (tol / k_N)^{2/3} usually leaves Hertz forces below tol.  Near jamming the harmonic
    # residual creeps down slowly while the Hertz one is long below tol, so the Hertz residual
    # is checked every ``chunk`` iterations (FIRE restarts there)
    t_h = max(tol, 0.1 * model.kn * (tol / model.kn) ** (2.0 / 3.0))
    done = 0
    res = _residual(packing, model)[1]
    while done < max_iter and not res < tol:
        st0 = fire(packing, sur, t_h, params=params, max_iter=min(chunk, max_iter - done))
        done += st0.iterations
        res = _residual(packing, model)[1]
        if st0.converged and not res < tol:
            if t_h > tol:
                t_h = tol
            else:
                break               # a harmonic minimum with overlaps: jammed
    return done, res


def relax_frictionless(packing, model: ContactModel, tol: float, *, method: str = "fire+newton",
                       switch_tol=(1e-6, 1e-9), params: FireParams = FireParams(),
                       max_iter: int = 10_000_000, surrogate_max_iter: int = 20_000,
                       surrogate_params: FireParams = FireParams(dt_max=0.2),
                       surrogate_chunk: int = 2_000,
                       jammed: bool | None = None,
                       cache: NewtonCache | None = None,
                       harmonic_fallback: bool = False,
                       scaled_dt: bool = True, scaled_chunk: int = 50_000) -> RelaxStatus:
    """Relax a frictionless packing in place to max |F_i^alpha| < tol (one preparation increment).

    ``method="fire"`` is the thesis's FIRE (Sec. 2.3.1) to ``tol``.  ``method="fire+newton"``:

    1. Hertz only, while the packing is not jammed (``jammed`` False or None): FIRE on the
       *harmonic* potential U = (1/2) k_N sum xi_N^2 to ``tol`` (at most ``surrogate_max_iter``
       iterations).  Both potentials vanish on the same set (no overlap), so a harmonic state with
       |F| < tol has xi_N < tol / k_N everywhere and Hertz forces below tol^{3/2}: an FB state of
       the Hertz model.  The harmonic contact stiffness does not vanish with the overlap, which
       removes the slow approach of Hertz FIRE to zero overlap (measured at N = 1024, phi = 0.70:
       ~160-250 harmonic iterations against 2,000-20,000 Hertz iterations per 1e-4 increment).
       This stage first stops at a harmonic residual 0.1 k_N (tol / k_N)^{2/3} (Hertz forces
       then mostly below tol) and uses ``surrogate_params`` (FIRE constants of Sec. 2.3.1 with
       dt_max = 0.2 t0, below the stability limit 2 / omega_max ~ 0.4 t0 of Hooke contacts of
       stiffness k_N on grains of mass >= m / 1.96): measured at N = 1024 near jamming
       (phi = 0.834), 4,000-8,000 iterations per increment against 12,000-25,000 to tol with
       dt_max = 0.1 t0.  The Hertz residual is checked every ``surrogate_chunk`` iterations
       (FIRE restarted there): near jamming the harmonic residual creeps down for 1e4 iterations
       while the Hertz one is already below tol.  Once Newton has been needed (jammed), this
       stage is skipped.
    2. FIRE with ``model`` down to the first threshold of ``switch_tol`` (thesis constants
       ``params``), then :func:`newton_frictionless` to ``tol``; if Newton fails (it restores
       the state), FIRE continues to the next threshold and Newton is tried again; after the
       last one FIRE finishes the job, so the result is always an FB state.  Measured at
       N = 1024, phi = 0.86 (Hertz): FIRE to 1e-6 takes ~90 iterations and Newton 4-6, against
       ~15,000 FIRE iterations to 1e-14.  If Newton finds no backbone (the packing has
       unjammed again), the harmonic stage (Hertz) and then FIRE to ``tol`` finish instead of
       the remaining thresholds.
    3. Every FIRE run with ``model`` in step 2 uses the stiffness-scaled dt_max
       (``scaled_dt``, default): FIRE's constants are those of Sec. 2.3.1 except that the
       largest time step follows the stability limit of the present contacts.

    Parameters
    ----------
    packing : Packing
        Frictionless state relaxed in place.
    model : ContactModel
        Frictionless force law (k_T = 0), Hertz or Hooke normal.
    tol : float
        F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke], > 0 (Sec. 2.3.1).
    method : {"fire", "fire+newton"}
        Relaxer (one of :data:`PREP_METHODS`).
    switch_tol : float or sequence of float
        FIRE-to-Newton thresholds [same units as ``tol``], each > 0, tried in the given order
        ("fire+newton" only); FIRE runs to max(``tol``, threshold) before each Newton.
    params : FireParams
        FIRE constants of the FIRE runs with ``model`` (thesis values by default).
    max_iter : int
        Iteration cap of each FIRE run with ``model``.
    surrogate_max_iter : int
        Iteration cap of one harmonic stage (Hertz, "fire+newton").
    surrogate_params : FireParams
        FIRE constants of the harmonic stage (default dt_max = 0.2 t0).
    surrogate_chunk : int
        Harmonic FIRE iterations between two checks of the Hertz residual.
    jammed : bool, optional
        True skips the harmonic stage at the start; False or None runs it (Hertz only).
        :func:`thesis_repro.protocols.prepare.compress` passes True once an increment needed
        Newton.
    cache : NewtonCache, optional
        Passed to :func:`newton_frictionless`: the last LU, reused for chord steps and
        updated in place (kept by :func:`thesis_repro.protocols.prepare.compress` for the
        whole path, so chord steps reach across increments).
    harmonic_fallback : bool
        Hertz: when Newton has failed at every threshold, try the capped harmonic stage before
        the final Hertz FIRE (opt-in: the ensemble check of docs/relaxer-speed.md was run
        without it).
    scaled_dt : bool
        Run the FIRE stages with ``model`` with dt_max = :func:`stiffness_dt_max` (the
        stability limit of the present contacts, at least ``params.dt_max``), re-estimated
        every ``scaled_chunk`` iterations.  At marginal jamming, where Newton fails and the
        packing unjams again, this cuts the final Hertz FIRE from ~1e6 to ~4e4 iterations
        (docs/relaxer-speed.md).  False: the FIRE constants ``params`` throughout.
    scaled_chunk : int
        FIRE iterations between two estimates of dt_max (``scaled_dt``).

    Returns
    -------
    RelaxStatus
        ``method`` names the stages that produced the final state, e.g. "harmonic FIRE",
        "FIRE+Newton", "FIRE (Newton failed)"; ``iterations`` counts FIRE iterations plus Newton
        iterations.

    Raises
    ------
    ValueError
        If ``method`` is not one of :data:`PREP_METHODS`, ``tol`` is not > 0, ``switch_tol``
        is empty or holds a threshold that is not > 0, or ``model`` is frictional.
    """
    if method not in PREP_METHODS:
        raise ValueError(f"method must be one of {PREP_METHODS}, got {method!r}")
    tol = _check_dt(tol, "tol")
    if model.frictional:
        raise ValueError("relax_frictionless needs a frictionless model (kt = 0)")
    switch_tol = tuple(float(x) for x in np.atleast_1d(switch_tol))
    if not switch_tol or not all(np.isfinite(x) and x > 0 for x in switch_tol):
        raise ValueError(f"switch_tol must be one or more thresholds > 0, got {switch_tol}")
    if method == "fire":
        return fire(packing, model, tol, max_iter=max_iter, params=params)
    its = 0

    def fire_model(t):
        if scaled_dt:
            return _fire_scaled(packing, model, t, params, max_iter, scaled_chunk)
        return fire(packing, model, t, max_iter=max_iter, params=params)

    if model.normal == "hertz" and not jammed:
        done, res = _surrogate_stage(packing, model, tol, surrogate_max_iter, surrogate_chunk,
                                     surrogate_params)
        its += done
        if res < tol:
            return RelaxStatus(True, its, res, tol, "harmonic FIRE")
    for k, sw in enumerate(switch_tol):
        st1 = fire_model(max(tol, sw))
        its += st1.iterations
        if not st1.converged or st1.residual < tol:
            return RelaxStatus(st1.converged, its, st1.residual, tol, "FIRE")
        st2 = newton_frictionless(packing, model, tol, cache=cache)
        its += st2.iterations
        if st2.converged:
            return RelaxStatus(True, its, st2.residual, tol,
                               "FIRE+Newton" + (f" (switch {sw:.0e})" if k else ""))
        if "no backbone" in st2.method:
            # unjammed again (marginal jamming): the harmonic stage for Hertz, then FIRE
            if model.normal == "hertz":
                done, res = _surrogate_stage(packing, model, tol, surrogate_max_iter,
                                             surrogate_chunk, surrogate_params)
                its += done
                if res < tol:
                    return RelaxStatus(True, its, res, tol, "harmonic FIRE")
            st3 = fire_model(tol)
            return RelaxStatus(st3.converged, its + st3.iterations, st3.residual, tol, "FIRE")
    if harmonic_fallback and model.normal == "hertz":
        # Newton failed at every threshold: often the packing has unjammed again without
        # Newton noticing (no decrease rather than no backbone), and Hertz FIRE then closes the
        # last overlaps as slowly as below jamming (measured at N = 1024, phi = 0.8382:
        # 1.48e6 iterations, 54 CPU-s).  The capped harmonic stage finds an unjammed FB state
        # if there is one; otherwise Hertz FIRE finishes as before.
        done, res = _surrogate_stage(packing, model, tol, surrogate_max_iter, surrogate_chunk,
                                     surrogate_params)
        its += done
        if res < tol:
            return RelaxStatus(True, its, res, tol, "harmonic FIRE (Newton failed)")
    st3 = fire_model(tol)
    return RelaxStatus(st3.converged, its + st3.iterations, st3.residual, tol,
                       "FIRE (Newton failed)")


# --- ensemble check: does a relaxer of the preparation path reach the same ensemble? -----------

#: Snapshots of the ensemble check (Chapter 3's range above jamming).
ENSEMBLE_PHIS = (0.84, 0.85, 0.86, 0.87, 0.88, 0.89, 0.90)
#: Per-snapshot quantities of :func:`ensemble_record` compared by :func:`compare_ensembles`.
ENSEMBLE_KEYS = ("Z", "P", "G0", "G_kt1", "rattlers")


def snapshot_record(packing, model) -> dict:
    """The ensemble quantities of one frictionless FB snapshot.

    Parameters
    ----------
    packing : Packing
        Frictionless FB snapshot (not modified: friction is switched on in a copy).
    model : ContactModel
        Frictionless force law of the snapshot (Hertz or Hooke normal), for ``P``, ``G0`` and
        ``residual``.  ``G_kt1`` uses the thesis model of the same normal law
        (:func:`thesis_repro.kernel.model.thesis_hertz` or
        :func:`thesis_repro.kernel.model.thesis_harmonic` with k_T / k_N = 1, k_N = 1).

    Returns
    -------
    dict
        ``phi``; ``Z``, contacts per grain on the backbone after iterated rattler removal
        (Z_Th = 2, App. D.1); ``rattlers`` (count); ``P``, the pressure [k_N d^{1/2} (Hertz),
        k_N (Hooke)]; ``G0``, the direct linear-response shear modulus G_A + G_NA
        (:func:`thesis_repro.analysis.rigidity.linear_response`) of the frictionless snapshot, and
        ``G_kt1`` of the same snapshot with friction k_T / k_N = 1 switched on (theta = 0,
        xi_T = 0, Sec. 2.3.2) [same units as P], both NaN when the snapshot is not jammed;
        ``residual``, max |F| [model force units].
    """
    from thesis_repro.kernel.model import thesis_harmonic, thesis_hertz
    from thesis_repro.protocols.prepare import residual, switch_on_friction
    from thesis_repro.analysis.rattlers import find_rattlers
    from thesis_repro.analysis.rigidity import linear_response
    rat = find_rattlers(packing, 2)
    keep = ~rat.rattler
    z = float(rat.z[keep].sum() / max(int(keep.sum()), 1))
    try:
        G0 = float(linear_response(packing, model, eigen=False, thesis=False)["G_direct"])
        pf = packing.copy()
        switch_on_friction(pf)
        fm = thesis_hertz(1.0) if model.normal == "hertz" else thesis_harmonic(1.0)
        G1 = float(linear_response(pf, fm, eigen=False, thesis=False)["G_direct"])
    except ValueError:          # not jammed: no backbone
        G0 = G1 = float("nan")
    return dict(phi=packing.phi, Z=z, rattlers=int(rat.count), P=pressure(packing, model),
                G0=G0, G_kt1=G1, residual=residual(packing, model))


def ensemble_record(n: int, model: ContactModel, relaxer: str, seed: int, *,
                    phis=ENSEMBLE_PHIS, increment: float = 1e-4, tol: float | None = None,
                    p_jam: float = 1e-12) -> dict:
    """One seed of the preparation path (random start at phi = 0.6, compression in increments
    ``increment`` with F_Th after every one, Sec. 2.3.1) with ``relaxer``, summarised.

    Parameters
    ----------
    n : int
        Number of grains N (even).
    model : ContactModel
        Frictionless normal law of the path ("hertz" or "hooke").
    relaxer : {"fire", "fire+newton"}
        Relaxer of every increment (:func:`thesis_repro.protocols.prepare.compress`).
    seed : int
        Seed of the random start.
    phis : sequence of float
        Snapshot packing fractions [dimensionless], each above 0.6 and below 1.
    increment : float
        Phi, the area-fraction increment [dimensionless] (thesis: 1e-4).
    tol : float, optional
        F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke] of the start and of every increment
        (default: the thesis's 1e-14).
    p_jam : float
        Pressure [k_N d^{1/2} for Hertz, k_N for Hooke] above which an FB state counts as
        jammed; phi_J is the first increment whose FB state exceeds it (the pressure of an
        unjammed FB state, from F_Th-level overlaps, is ~1e-20).

    Returns
    -------
    dict
        ``seed, n, normal, relaxer, cpu`` (CPU seconds of the compression, process time),
        ``phiJ`` (None if never jammed) and ``snaps`` {"%.2f" phi: :func:`snapshot_record`}.
    """
    import time
    from thesis_repro.protocols.prepare import F_TH, compress, random_start
    tol = F_TH if tol is None else tol
    p = random_start(n, model, seed=seed, tol=tol)
    state = {"phiJ": None}

    def on_inc(phi, st):
        if state["phiJ"] is None and pressure(p, model) > p_jam:
            state["phiJ"] = phi

    c0 = time.process_time()
    snaps = compress(p, model, list(phis), increment=increment, tol=tol, relaxer=relaxer,
                     on_increment=on_inc)
    cpu = time.process_time() - c0
    return dict(seed=int(seed), n=int(n), normal=model.normal, relaxer=relaxer, cpu=cpu,
                phiJ=state["phiJ"],
                snaps={f"{phi:.2f}": snapshot_record(s, model) for phi, (s, _) in snaps.items()})


def _ensemble_values(records):
    """{quantity name: array over seeds (NaN where undefined)} of ensemble records."""
    out = {"phiJ": np.array([np.nan if r["phiJ"] is None else r["phiJ"] for r in records],
                            float)}
    phis = sorted(set.intersection(*(set(r["snaps"]) for r in records))) if records else []
    for ph in phis:
        for k in ENSEMBLE_KEYS:
            out[f"{k}@{ph}"] = np.array([r["snaps"][ph][k] for r in records], float)
    return out


def compare_ensembles(a, b, *, z_max: float = 3.0) -> dict:
    """Compare two ensembles of :func:`ensemble_record` (e.g. the thesis's FIRE and the fast
    relaxer, on the same seeds): for each quantity the difference of the means over its
    standard error, z = (<b> - <a>) / sqrt(s_a^2 / n_a + s_b^2 / n_b) (Welch; s the sample
    standard deviation over seeds, NaNs — unjammed snapshots' G — left out), and, on the seeds
    present in both, the paired difference's mean over its standard error.

    Parameters
    ----------
    a, b : sequence of dict
        Records (each with at least two seeds with a finite value of a quantity for its z).
    z_max : float
        |z| above which a quantity counts as different.  With ~30 quantities compared, a
        threshold of 2 would flag one or two by chance alone (5 % each); 3 flags a
        difference of the ensembles with ~7 % chance of a false alarm among 30 independent
        normal quantities.

    Returns
    -------
    dict
        ``rows``: {quantity: dict(mean_a, sd_a, n_a, mean_b, sd_b, n_b, z, paired_mean,
        paired_z)}; ``different``: the quantities with |z| > ``z_max``; ``same``: True when
        there are none.
    """
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"each ensemble needs >= 2 records, got {len(a)} and {len(b)}")
    va, vb = _ensemble_values(list(a)), _ensemble_values(list(b))
    sa = {r["seed"]: i for i, r in enumerate(a)}
    sb = {r["seed"]: i for i, r in enumerate(b)}
    both = sorted(set(sa) & set(sb))
    rows = {}
    for k in va:
        if k not in vb:
            continue
        xa, xb = va[k][np.isfinite(va[k])], vb[k][np.isfinite(vb[k])]
        row = dict(mean_a=np.nan, sd_a=np.nan, n_a=int(xa.size), mean_b=np.nan, sd_b=np.nan,
                   n_b=int(xb.size), z=np.nan, paired_mean=np.nan, paired_z=np.nan)
        if xa.size >= 2 and xb.size >= 2:
            ma, mb = xa.mean(), xb.mean()
            sda, sdb = xa.std(ddof=1), xb.std(ddof=1)
            se = np.sqrt(sda ** 2 / xa.size + sdb ** 2 / xb.size)
            z = (mb - ma) / se if se > 0 else (0.0 if mb == ma else np.inf)
            row.update(mean_a=ma, sd_a=sda, mean_b=mb, sd_b=sdb, z=float(z))
        d = np.array([vb[k][sb[s]] - va[k][sa[s]] for s in both])
        d = d[np.isfinite(d)]
        if d.size >= 2:
            sed = d.std(ddof=1) / np.sqrt(d.size)
            row.update(paired_mean=float(d.mean()),
                       paired_z=float(d.mean() / sed) if sed > 0 else
                       (0.0 if d.mean() == 0 else np.inf))
        rows[k] = row
    different = [k for k, r in rows.items() if abs(r["z"]) > z_max]      # NaN: not compared
    return dict(rows=rows, different=different, same=not different)
