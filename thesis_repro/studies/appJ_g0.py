"""Linear-response rigidity G0 of the harmonic frictional model (App. J.2, Fig. J.1), in the store.

For each phi (one compression path, ``protocols.prepare``) and each k_T/k_N: friction switched on
(theta = 0, xi_T = 0), FIRE to F_Th = 1e-14 k_N d; theory G0 = g_A + g_NA by a sparse solve with the
Hessian of Eq. (4.20) and with the exact kernel Jacobian (``rigidity.rigidity``); simulation
G0 = [sigma(Delta gamma) - sigma(0)] / Delta gamma with Delta gamma = 1e-7 and FIRE + Newton to F_Th
(Eq. 4.15 stress).  Units: k_N.

One table is one record of the result store (:class:`thesis_repro.store.records.Store`, unit
:data:`G0_UNIT`, parameters :func:`g0_params`): computed once, loaded afterwards; with
``THESIS_REPRO_NO_COMPUTE=1`` a missing record raises
:class:`~thesis_repro.store.records.NotComputedError` naming the unit.
"""
from __future__ import annotations

import numpy as np

from thesis_repro.analysis.contacts import contact_keys
from thesis_repro.analysis.rigidity import lambda_min, rigidity
from thesis_repro.kernel.model import thesis_harmonic
from thesis_repro.protocols.prepare import (
    F_TH, prepare, relax, shear_stress, step_strain, switch_on_friction)
from thesis_repro.protocols.relax import relax_to_fb
from thesis_repro.store.records import Store, UnitResult

__all__ = ["G0_UNIT", "g0_params", "g0_table"]

#: store unit of the G0 tables
G0_UNIT = "ch4_g0_table"


def g0_params(n: int = 64, seed: int = 7, phis=(0.86, 0.88, 0.90),
              kts=(1e-4, 1e-2, 1e-1, 1.0, 10.0), dgamma: float = 1e-7) -> dict:
    """Store parameters of one G0 table (everything the values depend on).

    Parameters
    ----------
    n : int
        Number of grains, >= 2.
    seed : int
        Seed of the initial packing.
    phis : sequence of float
        Packing fractions of the compression path [dimensionless].
    kts : sequence of float
        Tangential stiffnesses k_T / k_N [dimensionless].
    dgamma : float
        Step strain Delta gamma of the simulated G0 [dimensionless], in (0, 1e-4].

    Returns
    -------
    dict
        ``n, seed, phis, kts, dgamma`` and the fixed protocol (compression increment 1e-2,
        intermediate tolerance 1e-10, FIRE, force threshold F_Th [k_N d]).

    Raises
    ------
    ValueError
        If ``n < 2`` or ``dgamma`` lies outside (0, 1e-4].
    """
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    if not (0 < dgamma <= 1e-4):
        raise ValueError(f"dgamma must lie in (0, 1e-4], got {dgamma}")
    return dict(n=int(n), seed=int(seed), phis=[float(p) for p in phis],
                kts=[float(k) for k in kts], dgamma=float(dgamma), increment=1e-2,
                tol_intermediate=1e-10, relax_method="fire", tol=F_TH)


def g0_table(n: int = 64, seed: int = 7, phis=(0.86, 0.88, 0.90),
             kts=(1e-4, 1e-2, 1e-1, 1.0, 10.0), dgamma: float = 1e-7, *,
             store: Store | None = None) -> dict:
    """Theory and simulated G0 over (phi, k_T/k_N) for one sample (App. J.2, Fig. J.1).

    Parameters
    ----------
    n, seed, phis, kts, dgamma
        See :func:`g0_params` (phis, kts and dgamma [dimensionless]).
    store : Store, optional
        Result store; default ``Store()`` (``THESIS_REPRO_RESULTS`` or ``./results``).

    Returns
    -------
    dict of 1-D arrays over the (phi, kt) grid (phi-major): phi, kt, G_sim, G_hessian,
    G_jacobian [k_N], contacts, lambda_min [k_N].

    Raises
    ------
    NotComputedError
        If the record is missing and ``THESIS_REPRO_NO_COMPUTE`` is set.
    RuntimeError
        If the relaxation after the step strain does not reach F_Th.
    """
    params = g0_params(n, seed, phis, kts, dgamma)
    st = store if store is not None else Store()
    return dict(st.get_or_compute(G0_UNIT, params, _g0_unit).arrays)


def _g0_unit(params: dict) -> UnitResult:
    """Compute the table of :func:`g0_table` for the parameters of :func:`g0_params`."""
    phis, kts, dgamma = tuple(params["phis"]), tuple(params["kts"]), params["dgamma"]
    base = prepare(params["n"], list(phis), thesis_harmonic(1.0), seed=params["seed"],
                   increment=params["increment"], tol_intermediate=params["tol_intermediate"],
                   relax_method=params["relax_method"])
    rows, worst = [], 0.0
    for phi in phis:
        for kt in kts:
            m = thesis_harmonic(kt)
            p = base[phi].copy()
            switch_on_friction(p)
            worst = max(worst, relax(p, m, params["tol"], method="fire").residual)
            s0 = shear_stress(p, m, symmetrized=True)
            gh = rigidity(p, m, matrix="hessian", stress="sym").G
            gj = rigidity(p, m, matrix="jacobian", stress="sym").G
            lam = lambda_min(p, m)
            q = p.copy()
            step_strain(q, dgamma)
            st = relax_to_fb(q, m, params["tol"])
            if not st.converged:
                raise RuntimeError(f"relaxation after the step failed (phi={phi}, kt={kt}): {st}")
            worst = max(worst, st.residual)
            gs = (shear_stress(q, m, symmetrized=True) - s0) / dgamma
            rows.append((phi, kt, gs, gh, gj, len(contact_keys(p)), lam))
    a = np.array(rows, float)
    out = dict(phi=a[:, 0], kt=a[:, 1], G_sim=a[:, 2], G_hessian=a[:, 3], G_jacobian=a[:, 4],
               contacts=a[:, 5], lambda_min=a[:, 6])
    # every relaxation reached F_Th (relax raises otherwise); the worst residual is recorded
    return UnitResult(arrays=out, status=dict(converged=True, residual=float(worst),
                                              tol=params["tol"]))
