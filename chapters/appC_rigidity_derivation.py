# %% [markdown]
# # Appendix C — derivation of G, checked step by step on a packing
#
# Claims checked numerically on one FB packing (N from the scale, seed 1, phi = 0.90):
#
# 1. Eq. (C.14) |Xi> = J~ |dq/dgamma>: residual of the printed J~ (3.38–3.39 and C.8–C.10)
#    against the *simulated* non-affine response, and of J itself (the force balance J u = b).
# 2. Xi of Eq. (3.37) equals b = dF~/dgamma of the affine step when xi_T = 0 (sign of Eq. 3.20).
# 3. -Theta/L^2 (Eq. 3.47, built with J) equals d sigma/dq; the printed Theta with J~ does not.
# 4. Eq. (3.42) G_A equals the affine stress derivative (with J_N of Eq. 3.27; the 3.20 sign
#    flips it).
# 5. Eigen-expansion (3.40/3.46) of M^{-1}J equals the sparse direct solve; the printed J~
#    expansion does not at large k_T/k_N.
#
# Why: Chapter 3's rigidity (Eq. 3.41) rests on App. C, which turns the force balance after a
# step strain into Eq. (C.14) and then expands the non-affine response in the eigenmodes of a
# modified Jacobian J~ (Eqs. 3.38–3.39, C.8–C.10).  Each step can be measured on a real packing
# against the simulated response, so a misprint shows up as a residual far above the
# relaxation accuracy (F_Th = 1e-14 and the strain step 1e-6 set that accuracy).

# %%
from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
meta, rows = aps.rigidity_derivation_checks(SCALE)   # one record of the store
for (kt, res_J, res_339, res_C, xi_b, th_J, th_t, ga, gna_sim, gna_dr, gna_er, gna_339,
     gna_C) in rows:
    print(f"k_T/k_N={kt:g}: C.14 residual |J u_sim - b|/|b| = {res_J:.1e}, printed J~ (3.39) "
          f"{res_339:.1e}, J~ (C.8-C.10) {res_C:.1e}; |Xi - b|/|b| = {xi_b:.1e}; "
          f"Theta(J) vs ds/dq {th_J:.1e}, Theta(J~) {th_t:.1e}; G_A(3.42)/G_A = {ga:.12f}")
    print(f"     G_NA: simulation {gna_sim:.8g}, direct {gna_dr:.8g}, eigen "
          f"{gna_er:.8g} (|diff| {abs(gna_dr - gna_er):.1e}), printed J~ {gna_339:.8g}, "
          f"App. C J~ {gna_C:.8g}")

# %% [markdown]
# ## Fig. C.14 (ours): the residual of Eq. (C.14) against k_T/k_N
#
# The thesis has no figure here; this one shows the first check at a glance.  With K = J the
# residual is the relaxation accuracy at every k_T/k_N; a printed J~ that were right would lie
# on the same curve.

# %%
fig, ax = new_figure()
ax.loglog(rows[:, 0], rows[:, 1], "ko-", label="J (force balance)")
ax.loglog(rows[:, 0], rows[:, 2], "rs-", label="J~ (3.38-3.39)")
ax.loglog(rows[:, 0], rows[:, 3], "b^-", label="J~ (C.8-C.10)")
ax.set(xlabel="k_T/k_N", ylabel="|K u_sim - Xi| / |Xi|  (Eq. C.14)")
ax.legend()
save_figure(fig, "fig_C_14_residual",
            dict(kt=rows[:, 0], res_J=rows[:, 1], res_J339=rows[:, 2], res_JC=rows[:, 3],
                 GNA_sim=rows[:, 8], GNA_direct=rows[:, 9], GNA_eigen=rows[:, 10],
                 GNA_J339=rows[:, 11], GNA_JC=rows[:, 12]), meta)

# %% [markdown]
# **Reading the numbers.** If Eq. (C.14) holds with J itself to the relaxation accuracy, the
# linear response is J u = b.  A printed J~ whose residual grows like k_T/k_N is wrong in its
# l–x blocks: flipping them breaks the pairing d f_ij/d l_i = d f_ij/d l_j used in C.5–C.7 (the
# derivation applies J_ii = -sum J_ji to the l columns, where J_ii^{zeta l} = +sum_j
# J_ij^{zeta l}).  Xi = b and Theta(J) = -L^2 ds/dq should hold to round-off; G_A of
# Eq. (3.42) holds with the sign of Eq. (3.27).  The eigen-expansion of M^{-1} J and the sparse
# direct solve should agree to round-off and both match the simulated G_NA.  The rigidity
# verdict of Chapter 3 that rests on this (claim C7) as stored by the validation suite:

# %%
print_claims("C7")
