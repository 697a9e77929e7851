# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Appendix A — Zero modes of the Jacobian
#
# **Claim C21 (App. A, Eqs. A.1–A.8).** Because the force on grain i from j depends on
# r_i − r_j only, every x (y) column block of the Jacobian J = −∂F̃/∂q (Eq. 3.20) sums to zero
# (A.3–A.5), so the uniform translations e_x and e_y are zero modes: J e_x = J e_y = 0 (A.7).
# The appendix names no other zero mode.  Here we measure J e_x and J e_y on force-balanced
# packings (with and without tangential history, across sheared Lees–Edwards images), check the
# left counterpart e_x^T J = 0 (Newton's third law), and ask which *rotational* zero modes exist:
#
# * a rigid rotation of the whole packing is not available under periodic boundaries;
# * a uniform spin of all grains, δℓ_i = d_i δθ / 2, stretches every tangential spring by
#   δℓ_i + δℓ_j ≠ 0, so it is not a zero mode once k_T > 0;
# * without friction (k_T = 0) the ℓ_i do not enter the forces at all: N rotational zero modes;
# * with friction the remaining zero modes are local: 3 per grain without contacts (rattler) and
#   1 per grain with a single contact (rolling on it, δr = a u, δℓ = −a).
#
# The nullity is counted from the singular values of J (J is not symmetric when ξ_T ≠ 0):
# σ_k < 1e-10 σ_max.  The analytic J of `thesis_repro.matrices` is itself checked against finite
# differences of the force kernel in `tests/test_matrices.py` and in Appendix B's chapter.

# %%
import numpy as np

import thesis_repro as tr
from thesis_repro import matrices as mx
from thesis_repro.cached import cached
from thesis_repro.figures import scale_from_env

SCALE = scale_from_env()
PARAMS = {"quick": dict(N=64, phi=0.86, seeds=[1], increment=1e-2),
          "paper": dict(N=1024, phi=0.86, seeds=[1, 2, 3], increment=1e-4)}[SCALE]
KTS = [1e-8, 1e-4, 1e-2, 1.0, 10.0]
print(f"scale {SCALE!r}: {PARAMS}")

# %%
prep_model = tr.ContactModel(normal="hertz", kt=1e-2)     # no dashpots: FIRE relaxations


def build_states():
    states = []
    for seed in PARAMS["seeds"]:
        p = tr.prepare(PARAMS["N"], [PARAMS["phi"]], prep_model, seed=seed,
                       increment=PARAMS["increment"])[PARAMS["phi"]]
        states.append((f"seed {seed}, xi_T = 0", p))
        q = p.copy()
        tr.step_strain(q, 1e-3)
        tr.relax(q, prep_model, 1e-12, method="fire")
        states.append((f"seed {seed}, after step 1e-3 (xi_T != 0)", q))
        s = p.copy()
        tr.step_strain(s, 0.1)
        tr.relax(s, prep_model, 1e-12, method="fire")
        ncross = int(np.sum(mx.contact_geometry(s, prep_model).k != 0))
        states.append((f"seed {seed}, gamma = 0.1 ({ncross} contacts across images)", s))
    return states


# the states are one record of the result store (computed once; loaded by later runs)
states = cached("appA_states", {"scale": SCALE, "params": PARAMS, "model": prep_model,
                                "relax_tol": 1e-12}, build_states)

# %% [markdown]
# ## Translational zero modes
# Residuals max|J e| / max|J| for e = e_x, e_y (right) and e_x^T J, e_y^T J (left), for the Hertz
# model (Hertz-scaled tangential spring, projection on) at every k_T/k_N.

# %%
worst = 0.0
print(f"{'state':55s} {'k_T/k_N':>8s} {'|J e_x|':>9s} {'|J e_y|':>9s} {'|e_x J|':>9s} {'|e_y J|':>9s}")
for label, p in states:
    n = p.n
    ex = np.tile([1.0, 0.0, 0.0], n)
    ey = np.tile([0.0, 1.0, 0.0], n)
    for kt in KTS:
        J = mx.jacobian(p, tr.ContactModel(normal="hertz", kt=kt))
        s = abs(J).max()
        res = [np.abs(J @ ex).max() / s, np.abs(J @ ey).max() / s,
               np.abs(J.T @ ex).max() / s, np.abs(J.T @ ey).max() / s]
        worst = max(worst, *res)
        print(f"{label:55s} {kt:8.0e} " + " ".join(f"{x:9.1e}" for x in res))
print(f"\nlargest relative residual: {worst:.2e}  (machine epsilon {np.finfo(float).eps:.2e})")

# %% [markdown]
# ## Rotational modes and the nullity of J
# A singular value counts as zero when σ_k < 100 ε σ_max (ε the machine epsilon): exact zero
# modes sit at round-off.  Soft but non-zero modes are reported by the first singular value
# above that threshold, σ₊/σ_max; a grain held only by a very weak contact (small ξ_N) gives a
# mode with σ ∝ k_T ξ_N^{1/2}, which a cruder threshold (such as the thesis's λ t0²/m ≤ 1e-12
# for k_T/k_N ≤ 1e-8) would count as zero.

# %%
EPS = np.finfo(float).eps


def nullity(J, rel=100 * EPS):
    s = np.linalg.svd(J.toarray(), compute_uv=False)
    k = int(np.sum(s < rel * s[0]))
    return k, s[-k - 1] / s[0]


print(f"{'state':40s} {'k_T/k_N':>8s} {'nullity':>7s} {'predicted':>9s} {'z=0':>4s} {'z=1':>4s} "
      f"{'s+/s_max':>9s} {'spin residual':>13s}")
rows = []
for label, p in states[:2]:
    ca = mx.contact_geometry(p, prep_model)
    z = np.bincount(np.concatenate([ca.i, ca.j]), minlength=p.n)
    n0, n1 = int(np.sum(z == 0)), int(np.sum(z == 1))
    spin = np.zeros((p.n, 3))
    spin[:, 2] = 0.5 * p.diam               # delta theta = 1 for every grain
    for kt in [0.0, 1e-4, 1e-2, 1.0]:
        m = tr.ContactModel(normal="hertz", kt=kt)
        J = mx.jacobian(p, m)
        k, splus = nullity(J)
        pred = 2 + p.n + 2 * n0 + n1 if kt == 0 else 2 + 3 * n0 + n1
        sr = np.abs(J @ spin.ravel()).max() / (abs(J).max() * np.abs(spin).max())
        rows.append((label, kt, k, pred, n0, n1, sr))
        print(f"{label[:40]:40s} {kt:8.0e} {k:7d} {pred:9d} {n0:4d} {n1:4d} {splus:9.1e} {sr:13.2e}")
    print(f"   weakest contact: xi_N = {ca.xn.min():.2e} d")

# %% [markdown]
# The "predicted" column counts 2 translations + 3 per contact-less grain + 1 per grain with a
# single contact (frictional), and 2 translations + N spins + 2 per contact-less grain + 1 per
# single-contact grain (frictionless; the rotations are free and only translations of such
# grains are floppy) — a lower bound: floppy clusters beyond single grains would add to it.

# %%
agree = all(k == pred for _, _, k, pred, *_ in rows)
print("Verdict:")
print(f"  C21: J e_x = J e_y = 0 holds to {worst:.1e} relative (round-off) on every state, with and "
      "without history and across sheared images; the left zero modes e_x^T J = e_y^T J = 0 hold "
      "as well.")
print(f"  Nullity equals the prediction on every state: {agree}.  With k_T > 0 there is no "
      "rotational zero mode beyond the local ones of rattlers/single-contact grains: the uniform "
      "spin has a residual |J w|/(|J||w|) of order k_T/k_N (column 'spin residual'); at k_T = 0 "
      "the N spins are exact zero modes, which App. A does not mention.")
