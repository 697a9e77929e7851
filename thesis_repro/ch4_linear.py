"""Linear-response rigidity G0 of the harmonic frictional model (App. J.2, Fig. J.1), cached.

For each phi (one compression path, ``protocols.prepare``) and each k_T/k_N: friction switched on
(theta = 0, xi_T = 0), FIRE to F_Th = 1e-14 k_N d; theory G0 = g_A + g_NA by a sparse solve with the
Hessian of Eq. (4.20) and with the exact kernel Jacobian (``ch4.rigidity``); simulation
G0 = [sigma(Delta gamma) - sigma(0)] / Delta gamma with Delta gamma = 1e-7 and FIRE + Newton to F_Th
(Eq. 4.15 stress).  Units: k_N.
"""
from __future__ import annotations

import os

import numpy as np

from . import ch4
from .aqs import _atomic_savez
from .ch4_runs import results_dir
from .model import thesis_harmonic
from .protocols import F_TH, prepare, relax, step_strain, switch_on_friction
from .relaxers import relax_to_fb

__all__ = ["g0_table"]


def g0_table(n: int = 64, seed: int = 7, phis=(0.86, 0.88, 0.90),
             kts=(1e-4, 1e-2, 1e-1, 1.0, 10.0), dgamma: float = 1e-7) -> dict:
    """Theory and simulated G0 over (phi, k_T/k_N) for one sample, cached under results_dir().

    Returns
    -------
    dict of 1-D arrays over the (phi, kt) grid: phi, kt, G_sim, G_hessian, G_jacobian, contacts,
    lambda_min [k_N].
    """
    phis = tuple(float(p) for p in phis)
    kts = tuple(float(k) for k in kts)
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    if not (0 < dgamma <= 1e-4):
        raise ValueError(f"dgamma must lie in (0, 1e-4], got {dgamma}")
    name = (f"g0_N{n}_s{seed}_phi{'-'.join(f'{p:g}' for p in phis)}_kt"
            f"{'-'.join(f'{k:g}' for k in kts)}_dg{dgamma:g}.npz")
    path = os.path.join(results_dir(), name)
    if os.path.exists(path):
        with np.load(path) as d:
            return {k: d[k] for k in d.files}
    base = prepare(n, list(phis), thesis_harmonic(1.0), seed=seed, increment=1e-2,
                   tol_intermediate=1e-10, relax_method="fire")
    rows = []
    for phi in phis:
        for kt in kts:
            m = thesis_harmonic(kt)
            p = base[phi].copy()
            switch_on_friction(p)
            relax(p, m, F_TH, method="fire")
            s0 = ch4.stress(p, m)
            gh = ch4.rigidity(p, m, matrix="hessian")
            gj = ch4.rigidity(p, m, matrix="jacobian")
            lam = ch4.lambda_min(p, m)
            q = p.copy()
            step_strain(q, dgamma)
            st = relax_to_fb(q, m, F_TH)
            if not st.converged:
                raise RuntimeError(f"relaxation after the step failed (phi={phi}, kt={kt}): {st}")
            gs = (ch4.stress(q, m) - s0) / dgamma
            rows.append((phi, kt, gs, gh, gj, len(ch4.contact_keys(p)), lam))
    a = np.array(rows, float)
    out = dict(phi=a[:, 0], kt=a[:, 1], G_sim=a[:, 2], G_hessian=a[:, 3], G_jacobian=a[:, 4],
               contacts=a[:, 5], lambda_min=a[:, 6])
    _atomic_savez(path, **out)
    return out
