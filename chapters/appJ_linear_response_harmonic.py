# %% [markdown]
# # Appendix J.2 — linear-response rigidity G0 of harmonic frictional grains (Fig. J.1, claim C20)
#
# **Thesis claim.** For the harmonic model, G0 from the eigenvalue analysis (g_A + g_NA at gamma = 0,
# Eqs. 4.42–4.48) agrees perfectly with the simulated G0 for all k_T/k_N and phi (5 samples each).
#
# **Computation** (`thesis_repro.studies.appJ_g0.g0_table`, one record per sample): each sample
# (quick: one of N = 64, seed 7; paper: the thesis's five, N = 128, seeds 7-11) compressed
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
from thesis_repro.studies.scales import ch4_params
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
N, SEEDS = ch4_params(SCALE)["appj_n"], ch4_params(SCALE)["appj_seeds"]
TABLES = [g0_table(N, s) for s in SEEDS]   # one record of the result store per sample
T = {k: TABLES[0][k] for k in ("phi", "kt")}
for k in ("G_sim", "G_hessian", "G_jacobian", "contacts", "lambda_min"):
    v = np.array([t[k] for t in TABLES])
    T[k], T[k + "_sd"] = v.mean(0), v.std(0)
meta = dict(N=N, samples=len(SEEDS), scale=SCALE, seeds=list(SEEDS),
            relaxer="fire (state), fire+newton (step)", dgamma=1e-7)

# %% [markdown]
# ## Fig. J.1 — G0 against k_T/k_N for each phi (open: theory with H, filled: simulation)
# The mean over the samples, with their standard deviation as error bars (ddof = 0; one sample at
# the quick scale).  One line per state follows the figure: the mean simulated G0, the mean theory
# with the Hessian and with the exact kernel Jacobian, and the largest difference within one
# sample (theory and simulation are compared sample by sample, not through the means).

# %%
fig, ax = new_figure()
for phi in np.unique(T["phi"]):
    s = T["phi"] == phi
    line = ax.errorbar(T["kt"][s], T["G_sim"][s], yerr=T["G_sim_sd"][s], fmt="o-", ms=4,
                       label=f"phi = {phi:.2f} simulation").lines[0]
    ax.set_xscale("log")
    ax.semilogx(T["kt"][s], T["G_hessian"][s], "s", ms=7, mfc="none", color=line.get_color(),
                label=f"phi = {phi:.2f} theory (H)")
ax.set(xlabel="k_T / k_N", ylabel="G0 [k_N]")
ax.legend(fontsize=6)
save_figure(fig, "fig_J_1", T, meta,
            caption="harmonic linear-response G0 against k_T/k_N: simulation vs theory (H)")
dH = np.array([np.abs(t["G_hessian"] - t["G_sim"]) for t in TABLES])      # per sample
dJ = np.array([np.abs(t["G_jacobian"] - t["G_sim"]) for t in TABLES])
dHJ = np.array([np.abs(t["G_hessian"] - t["G_jacobian"]) for t in TABLES])
for k, (phi, kt) in enumerate(zip(T["phi"], T["kt"])):
    print(f"phi = {phi:.2f}, k_T/k_N = {kt:g}: G0 sim {T['G_sim'][k]:.8f} "
          f"+- {T['G_sim_sd'][k]:.1e}, "
          f"theory H {T['G_hessian'][k]:.8f}, theory J {T['G_jacobian'][k]:.8f}; max over samples "
          f"|G_H - G_sim| {dH[:, k].max():.1e}, |G_J - G_sim| {dJ[:, k].max():.1e}; contacts "
          f"{T['contacts'][k]:.1f}")
print(f"{len(SEEDS)} sample(s): max |G_H - G_sim| = {dH.max():.1e} k_N, max |G_J - G_sim| = "
      f"{dJ.max():.1e} k_N, max |G_H - G_J| = {dHJ.max():.1e} k_N")

# %% [markdown]
# ## Reading the numbers
# C20 holds on this sample if theory and simulation agree to the expected ~1e-5 k_N at every
# (phi, k_T/k_N) (the largest difference is expected at the loosest packing and smallest k_T,
# where lambda_min is smallest), for the Hessian and for the exact Jacobian alike.  At gamma = 0,
# xi_T = 0 right after friction is switched on (the frictionless FB state is already balanced,
# so no history builds), hence the Hessian and the kernel Jacobian, which differ by
# k_T |xi_T| / r (App. I), should give the same G0 to round-off (max |G_H - G_J| above).
# Where we differ: at the quick scale one sample, not 5 (the paper scale has the thesis's five).
# The stored verdict:

# %%
print_claims("C20")
