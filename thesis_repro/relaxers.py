"""Fast relaxers to the force-balanced state |F~_i^alpha| < F_Th (Sec. 2.3.2, SPEC §2).

* ``"damped"`` — the thesis's damped dynamics (velocity Verlet with drag, dt = 0.01 t0;
  :func:`thesis_repro.protocols.relax_damped`).  Converges at a rate ~ lambda_min / eta_D.
* ``"fire"`` — FIRE with tangential history (:func:`thesis_repro.integrate.fire`).
* ``"newton"`` — :func:`newton_polish`: Newton iterations with the exact sparse kernel
  Jacobian J = -dF~/dq of :func:`thesis_repro.hessian.harmonic_jacobian` (which equals the Hessian of
  Eq. 4.20 plus the history terms); each Newton displacement is applied through
  ``evaluate_forces(..., dq=step, update=True)``, i.e. with the kernel's own tangential-history
  increment rule, exactly as a relaxation step of FIRE or of the dynamics would be.
* ``"fire+newton"`` — FIRE down to ``switch_tol`` and Newton from there (the default of the AQS
  driver).  If Newton fails (residual not decreasing, a step larger than ``max_step`` or the
  iteration cap) the state is restored and FIRE finishes the job, so the result is always an FB
  state of the FIRE basin.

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

import warnings

import numpy as np
import scipy.sparse.linalg as spla

from .hessian import _check_model, harmonic_jacobian
from .integrate import RelaxStatus, evaluate_forces, fire, _check_count, _check_dt
from .model import ContactModel
from .protocols import relax_damped

METHODS = ("damped", "fire", "newton", "fire+newton")

__all__ = ["METHODS", "newton_polish", "relax_to_fb"]


def _residual(packing, model):
    F, _ = evaluate_forces(packing, model, v=np.zeros_like(packing.v), update=False)
    return F, float(np.max(np.abs(F))) if F.size else 0.0


def _active(packing, model):
    from .ch4 import active_dofs
    return active_dofs(packing, model)


def newton_polish(packing, model: ContactModel, tol: float, *, max_iter: int = 20,
                  max_step: float = 1e-2) -> RelaxStatus:
    """Newton iterations J delta = F~ with the exact sparse kernel Jacobian, in place.

    Parameters
    ----------
    tol : float
        F_Th [k_N d], > 0.
    max_iter : int
        Cap on Newton iterations.
    max_step : float
        Largest allowed |delta q| component [d]; a larger step means the linearization is not
        trustworthy (e.g. an instability) and the polish gives up.

    Returns
    -------
    RelaxStatus
        ``converged`` False when the residual did not drop below ``tol``; on failure the state is
        restored to the input (so the caller can fall back to FIRE).
    """
    tol = _check_dt(tol, "tol")
    max_iter = _check_count("max_iter", max_iter, 1)
    _check_model(model)
    from .guards import check_packing
    check_packing(packing)
    backup = packing.copy()
    F, res = _residual(packing, model)
    it = 0
    n = packing.n
    ok = True
    while res >= tol and it < max_iter:
        it += 1
        J = harmonic_jacobian(packing, model)
        dofs = _active(packing, model)
        b = F.ravel()
        if np.abs(np.delete(b, dofs)).max(initial=0.0) >= tol:
            ok = False          # a force on a grain without contacts cannot be Newton-solved
            break
        Js = J[dofs][:, dofs].tocsc()
        # translations: pin x, y of the first active grain (Sum F = 0 makes the system consistent)
        pin = np.flatnonzero((dofs % 3) < 2)[:2]
        keep = np.setdiff1d(np.arange(len(dofs)), pin)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", spla.MatrixRankWarning)
                dk = spla.spsolve(Js[keep][:, keep].tocsc(), b[dofs][keep])
        except (RuntimeError, spla.MatrixRankWarning):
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

    Returns
    -------
    RelaxStatus
        ``method`` names the relaxer(s) that produced the final state, e.g. "FIRE+Newton" or
        "FIRE (Newton failed)".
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
        return RelaxStatus(True, st1.iterations + st2.iterations, st2.residual, tol,
                           "FIRE+Newton")
    st3 = fire(packing, model, tol, max_iter=fire_max_iter)
    return RelaxStatus(st3.converged, st1.iterations + st3.iterations, st3.residual, tol,
                       "FIRE (Newton failed)")
