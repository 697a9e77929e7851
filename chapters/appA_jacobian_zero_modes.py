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
# σ_k < 1e-10 σ_max.  The analytic J of `thesis_repro.analysis.matrices` is itself checked against finite
# differences of the force kernel in `tests/test_matrices.py` and in Appendix B's chapter.

# %%
from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
PARAMS, prep_model, states = aps.zero_mode_states(SCALE)   # one record of the store
print(f"scale {SCALE!r}: {PARAMS}")

# %% [markdown]
# ## Translational zero modes
#
# Residuals max|J e| / max|J| for e = e_x, e_y (right, Eq. A.7) and e_x^T J, e_y^T J (left),
# for the Hertz model (Hertz-scaled tangential spring, projection on) at every k_T/k_N.  The
# right residual is App. A's statement; the left one is Newton's third law (the force on j
# from i is minus that on i from j, so every row block of J sums to zero too).  Both should
# sit at round-off, a few machine epsilons, on every state: with and without tangential
# history and with pairs across the sheared images.

# %%
T = aps.translation_residuals(states)
print(f"{'state':55s} {'k_T/k_N':>8s} {'|J e_x|':>9s} {'|J e_y|':>9s} {'|e_x J|':>9s} {'|e_y J|':>9s}")
for label, kt, *res in T:
    print(f"{label:55s} {kt:8.0e} " + " ".join(f"{x:9.1e}" for x in res))
worst = max(max(r[2:]) for r in T)
print(f"\nlargest relative residual: {worst:.2e}  (machine epsilon {aps._EPS:.2e})")

# %% [markdown]
# ## Rotational modes and the nullity of J
#
# A singular value counts as zero when sigma_k < 100 eps sigma_max (eps the machine epsilon):
# exact zero modes sit at round-off.  Soft but non-zero modes are reported by the first
# singular value above that threshold, sigma_+/sigma_max; a grain held only by a very weak
# contact (small xi_N) gives a mode with sigma ~ k_T xi_N^{1/2}, which a cruder threshold (such
# as the thesis's lambda t0^2/m <= 1e-12 for k_T/k_N <= 1e-8) would count as zero.

# %%
rows = aps.nullity_table(states[:2], prep_model)
print(f"{'state':40s} {'k_T/k_N':>8s} {'nullity':>7s} {'predicted':>9s} {'z=0':>4s} {'z=1':>4s} "
      f"{'s+/s_max':>9s} {'spin residual':>13s}")
for r in rows:
    print(f"{r['label'][:40]:40s} {r['kt']:8.0e} {r['nullity']:7d} {r['predicted']:9d} "
          f"{r['z0']:4d} {r['z1']:4d} {r['splus']:9.1e} {r['spin']:13.2e}")
print("weakest contact per state: " + ", ".join(sorted({f"xi_N = {r['xn_min']:.2e} d"
                                                        for r in rows})))
print(f"nullity equals the prediction on every state: "
      f"{all(r['nullity'] == r['predicted'] for r in rows)}")

# %% [markdown]
# The "predicted" column counts 2 translations + 3 per contact-less grain + 1 per grain with a
# single contact (frictional), and 2 translations + N spins + 2 per contact-less grain + 1 per
# single-contact grain (frictionless; the rotations are free and only translations of such
# grains are floppy) — a lower bound: floppy clusters beyond single grains would add to it.
#
# What to read off: the translational residuals are the content of App. A (claim C21, whose
# stored verdict follows).  The nullity line says whether any zero mode exists beyond the
# translations and the local modes of rattlers and single-contact grains.  By the argument
# above, the spin residual of a uniform rotation of all grains should be of order k_T/k_N with
# friction, and at k_T = 0 the N spins are exact zero modes, which App. A does not mention.

# %%
print_claims("C21")
