# %% [markdown]
# # Appendix J.2 — linear-response rigidity G0 of harmonic frictional grains (Fig. J.1, claim C20)
#
# **Thesis claim.** For the harmonic model, G0 from the eigenvalue analysis (g_A + g_NA at gamma = 0,
# Eqs. 4.42–4.48) agrees perfectly with the simulated G0 for all k_T/k_N and phi (5 samples each).
#
# **Computation** (`thesis_repro.studies.appJ_g0.g0_table`, cached): one N = 64 sample (seed 7) compressed
# through phi = 0.86, 0.88, 0.90; for each k_T/k_N in {1e-4, 1e-2, 1e-1, 1, 10}: friction switched on,
# FIRE to F_Th = 1e-14 k_N d; theory by a sparse solve with the Hessian of Eq. (4.20) and with the exact
# kernel Jacobian; simulation from a step strain Delta gamma = 1e-7 relaxed by FIRE + Newton to F_Th.
# Expected agreement: the O(Delta gamma) curvature |g'| Delta gamma <~ 10 k_N x 1e-7 = 1e-6 k_N plus the
# force-threshold error F_Th / (lambda_min Delta gamma) ~ 1e-5 k_N.
#
# Why: Chapter 4's theory of the rigidity under finite strain must first be right at gamma = 0,
# in the linear regime that Chapter 3 treated for the Hertz model.  App. J.2 checks it for the
# harmonic model over k_T/k_N and phi; it is the harmonic counterpart of Fig. 3.10.

# %%
import numpy as np

from thesis_repro.studies.appJ_g0 import g0_table
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
N, SEED = (64, 7) if SCALE == "quick" else (128, 7)
T = g0_table(N, SEED)   # one record of the result store
meta = dict(N=N, samples=1, scale=SCALE, seed=SEED, relaxer="fire (state), fire+newton (step)",
            dgamma=1e-7)

# %% [markdown]
# ## Fig. J.1 — G0 against k_T/k_N for each phi (open: theory with H, filled: simulation)
# One line per state follows the figure: the simulated G0, the theory with the Hessian and with
# the exact kernel Jacobian, and their differences, then the largest differences over the table.

# %%
fig, ax = new_figure()
for phi in np.unique(T["phi"]):
    s = T["phi"] == phi
    line, = ax.semilogx(T["kt"][s], T["G_sim"][s], "o-", ms=4, label=f"phi = {phi:.2f} simulation")
    ax.semilogx(T["kt"][s], T["G_hessian"][s], "s", ms=7, mfc="none", color=line.get_color(),
                label=f"phi = {phi:.2f} theory (H)")
ax.set(xlabel="k_T / k_N", ylabel="G0 [k_N]")
ax.legend(fontsize=6)
save_figure(fig, "fig_J_1", T, meta,
            caption="harmonic linear-response G0 against k_T/k_N: simulation vs theory (H)")
for row in zip(T["phi"], T["kt"], T["G_sim"], T["G_hessian"], T["G_jacobian"], T["contacts"]):
    phi, kt, gs, gh, gj, z = row
    print(f"phi = {phi:.2f}, k_T/k_N = {kt:g}: G0 sim {gs:.8f}, theory H {gh:.8f} (diff {gh - gs:+.1e}), "
          f"theory J {gj:.8f} (diff {gj - gs:+.1e}); contacts {int(z)}")
print(f"max |G_H - G_sim| = {np.abs(T['G_hessian'] - T['G_sim']).max():.1e} k_N, "
      f"max |G_J - G_sim| = {np.abs(T['G_jacobian'] - T['G_sim']).max():.1e} k_N, "
      f"max |G_H - G_J| = {np.abs(T['G_hessian'] - T['G_jacobian']).max():.1e} k_N")

# %% [markdown]
# ## Reading the numbers
# C20 holds on this sample if theory and simulation agree to the expected ~1e-5 k_N at every
# (phi, k_T/k_N) (the largest difference is expected at the loosest packing and smallest k_T,
# where lambda_min is smallest), for the Hessian and for the exact Jacobian alike.  At gamma = 0,
# xi_T = 0 right after friction is switched on (the frictionless FB state is already balanced,
# so no history builds), hence the Hessian and the kernel Jacobian, which differ by
# k_T |xi_T| / r (App. I), should give the same G0 to round-off (max |G_H - G_J| above).
# Where we differ: one sample, not 5; the thesis's ensemble average is a paper-scale run.
# The stored verdict:

# %%
print_claims("C20")
