"""Rigidity measured by simulation: a step strain and the relaxation back to force balance
(Sec. 3.2, Eqs. 3.10-3.13 and 3.16-3.18).

This is the protocol against which the linear response of :mod:`thesis_repro.analysis.rigidity` is
checked: G = (sigma(FB at Delta gamma) - sigma(FB at 0)) / Delta gamma [G*] (Eq. 3.18).  It runs
a relaxation, so it lives with the protocols and not with the analysis of one state.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from thesis_repro.analysis.modes import UnjammedWarning
from thesis_repro.protocols.prepare import F_TH, relax, shear_stress, step_strain
from thesis_repro.analysis.rattlers import touching_pairs
from thesis_repro.analysis.rigidity import unjammed_message

__all__ = ["SimResult", "simulated_rigidity"]


@dataclass
class SimResult:
    """Simulated rigidity of one step strain (Eq. 3.18, :func:`simulated_rigidity`).

    Attributes
    ----------
    G : float
        (sigma(FB at Delta gamma) - sigma(FB at 0)) / Delta gamma [G*] (Eq. 3.18).
    G_A_step : float
        Stress change of the affine step alone / Delta gamma [G*].
    sigma0, sigma1 : float
        sigma_xy (Eq. 3.16) at the FB state before and after the step [G*] (force / length).
    dgamma : float
        The strain step Delta gamma [dimensionless].
    u_na : ndarray (3N,)
        Non-affine displacement per unit strain [d], Eqs. (3.12)-(3.13).
    u_aff : ndarray (3N,)
        Affine displacement per unit strain (y_i in the x entries) [d].
    iterations : int
        Iterations of the relaxation.
    residual : float
        Force residual the relaxation reached [k_N d^{3/2} Hertz, k_N d Hooke].
    contacts_changed : int
        Contacts created or broken by the step.
    """

    G: float
    G_A_step: float
    sigma0: float
    sigma1: float
    dgamma: float
    u_na: np.ndarray
    u_aff: np.ndarray
    iterations: int
    residual: float
    contacts_changed: int


def simulated_rigidity(packing, model, dgamma: float = 1e-6, *, tol: float | None = None,
                       method: str = "fire", max_iter: int = 5_000_000,
                       fire_params=None) -> SimResult:
    """Step strain and relaxation to F_Th (Sec. 3.2, Eqs. 3.10-3.13, 3.16-3.18).

    Parameters
    ----------
    packing : Packing at force balance (not modified)
    model : ContactModel
    dgamma : float
        Delta gamma [dimensionless] (thesis 1e-6), nonzero and |dgamma| <= 1e-2.
    tol : float
        F_Th [k_N d^{3/2} Hertz, k_N d Hooke] (default :data:`thesis_repro.protocols.prepare.F_TH`).
    method : {"fire", "damped"}
        Relaxation (default FIRE with history; see the module docstring).
    max_iter : int
        Iteration cap of the relaxation (raises NotConvergedError when hit).
    fire_params : FireParams, optional
        FIRE constants (default: the thesis's); a smaller ``dt_max`` is needed for stiff
        tangential springs (k_T/k_N >~ 50), where FIRE with dt_max = 0.1 t0 diverges.

    Returns
    -------
    SimResult
        G [G*], the stresses, the displacements [d] and the relaxation's status.

    Raises
    ------
    ValueError
        If ``dgamma`` is zero, not finite or |dgamma| > 1e-2.

    Warns
    -----
    UnjammedWarning
        If the packing is not jammed (:func:`unjammed_message`): G is then relaxation noise.
    """
    dgamma = float(dgamma)
    if not (math.isfinite(dgamma) and 0 < abs(dgamma) <= 1e-2):
        raise ValueError(f"dgamma must satisfy 0 < |dgamma| <= 1e-2, got {dgamma}")
    tol = F_TH if tol is None else tol
    msg = unjammed_message(packing, model=model)
    if msg is not None:
        warnings.warn(msg + "; the simulated G is relaxation noise at the F_Th level",
                      UnjammedWarning, stacklevel=2)
    p0 = packing.copy()
    s0 = shear_stress(p0, model)
    pi0, pj0 = touching_pairs(p0)
    p1 = packing.copy()
    step_strain(p1, dgamma)
    sA = shear_stress(p1, model)
    kw = {"max_iter": max_iter} if method == "fire" else {"max_steps": max_iter}
    if fire_params is not None and method == "fire":
        kw["params"] = fire_params
    st = relax(p1, model, tol, method=method, **kw)
    s1 = shear_stress(p1, model)
    pi1, pj1 = touching_pairs(p1)
    k0 = set(zip(pi0.tolist(), pj0.tolist()))
    k1 = set(zip(pi1.tolist(), pj1.tolist()))
    u_aff = np.zeros((packing.n, 3))
    u_aff[:, 0] = packing.q[:, 1]
    u_na = ((p1.q - packing.q) / dgamma - u_aff).ravel()
    return SimResult((s1 - s0) / dgamma, (sA - s0) / dgamma, s0, s1, dgamma, u_na,
                     u_aff.ravel(), st.iterations, st.residual, len(k0 ^ k1))
