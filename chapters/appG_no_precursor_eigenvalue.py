# %% [markdown]
# # Appendix G — the smallest eigenvalue near stress-drop points (Figs. G.1–G.3, and the approach of Fig. 4.3)
#
# **Thesis claims.** With decimal refinement of the strain step (Delta gamma_in = 1e-4 divided by
# 10 at each detected plastic step, down to Delta gamma_Th), the critical strain gamma_c of a stress
# drop converges as Delta gamma_Th -> 0 (unchanged below 1e-6, Fig. G.2, claim C17); the smallest
# non-zero Hessian eigenvalue shows **no precursor**: it does not vanish as
# (gamma_c - gamma)^{1/2} on the approach but jumps at gamma_c (Figs. 4.3, G.3; claim C16), unlike
# non-harmonic (Hertzian, Lennard-Jones) systems.
#
# **Computation.** Harmonic model of Chapter 4 (k_T/k_N = 1, projection of Eq. 4.10, phi = 0.90),
# the quick-scale sample of `thesis_repro.studies.ch4_aqs` (N = 128, seed 1). Its largest stress drop of the
# Delta gamma_in = 1e-4 run is refined with the AQS driver to Delta gamma_Th = 1e-5 … 1e-8 (cached
# branches) and with `thesis_repro.studies.appG_precursor.refine_event` to 1e-10 (stress-drop criterion with a
# threshold of 1/10 of the coarse drop). States are then relaxed at s = gamma_c - gamma =
# 10^{-k/4} (1e-9 <= s) from the refinement path, and lambda_min = A s^beta is fitted.
# **Control:** the same detector on a frictionless Hertz packing (N = 64, seed 2, phi = 0.90), whose
# largest stress drop in a scan with Delta gamma = 1e-3 to gamma = 0.05 is a saddle-node bifurcation.
# Relaxer everywhere: FIRE to 1e-9 then Newton with the exact sparse kernel Jacobian, to
# F_Th = 1e-14.

# %%
import numpy as np

from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
G = aps.event_refinement(SCALE)   # every run and study is a record of the store
spec, g0, branches, harm, hertz = G["spec"], G["g0"], G["branches"], G["harmonic"], G["hertz0"]
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0,
            relaxer="fire+newton")

# %% [markdown]
# ## Fig. G.1 — stress–strain curves around the stress drop for each Delta gamma_Th
# Upper branch: states before the drop; lower branch: after.  Only the extent of each branch
# depends on Delta gamma_Th: the states themselves are the same force-balanced states, reached
# with smaller steps.  The thesis uses this figure to show that backtracking does not change
# the physics of the event, only how precisely its strain is known; the 1e-10 curve (black)
# comes from the finer stress-drop detector of `thesis_repro.studies.appG_precursor`, which stops at
# gamma_c+ and does not follow the branch after the drop.  The window is 2e-4 before and
# 2.5e-4 after the coarse gamma_c-, wide enough to show both branches at every threshold.

# %%
fig, ax = new_figure()
cols = {}
for th, (rec, evs) in sorted(branches.items(), reverse=True):
    sel = (rec["gamma"] > g0 - 2e-4) & (rec["gamma"] < g0 + 2.5e-4)
    ax.plot(rec["gamma"][sel], rec["sigma"][sel], "o-", ms=3, lw=0.6, label=f"{th:g}")
    cols[f"gamma_th{th:g}"] = rec["gamma"][sel]
    cols[f"sigma_th{th:g}"] = rec["sigma"][sel]
gp = np.r_[harm["path_gamma"], harm["gamma_plus"]]
sp_ = np.r_[harm["path_sigma"], harm["sigma_plus"]]
ax.plot(gp, sp_, "k.", ms=3, label="1e-10 (to gamma_c+)")
cols["gamma_th1e-10"], cols["sigma_th1e-10"] = gp, sp_
ax.set(xlabel="gamma", ylabel="sigma [k_N]")
ax.legend(title="Delta gamma_Th", fontsize=7)
save_figure(fig, "fig_G_1", cols, meta, caption="stress near the first event for several Delta gamma_Th")

# %% [markdown]
# ## Fig. G.2 — gamma_c against Delta gamma_Th
# gamma_c is the strain at the end of the accepted plastic step (gamma_c+).  Decimal refinement
# brackets the event within Delta gamma_Th, so convergence means
# |gamma_c(th) - gamma_c(1e-10)| <= th; each printed line says whether it holds.

# %%
ths, gcs = aps.gamma_c_convergence(G)
fig, ax = new_figure()
ax.semilogx(ths, gcs, "o-")
ax.set(xlabel="Delta gamma_Th", ylabel="gamma_c")
save_figure(fig, "fig_G_2", dict(dgamma_th=ths, gamma_c=gcs), meta,
            caption="location gamma_c of the first event against Delta gamma_Th")
for t, g in zip(ths, gcs):
    d = abs(g - gcs[0])
    print(f"Delta gamma_Th = {t:.0e}: gamma_c = {g:.11f}, |gamma_c - gamma_c(1e-10)| = "
          f"{d:.1e} (bound {t:.0e}) -> {'within' if d <= t + 1e-10 else 'OUTSIDE'}")

# %%
print_claims("C17")

# %% [markdown]
# ## Fig. G.3 — lambda_min near gamma_c (Delta gamma_Th = 1e-10), harmonic model and Hertz control
# Left: the harmonic sample: lambda_min on the decimal path and at the approach states, and its
# value at gamma_c+.  Right: the same for the frictionless Hertz control, where a saddle-node
# bifurcation makes lambda_min fall to zero on the approach.

# %%
fig, axs = new_figure(1, 2, figsize=(9, 3.6))
cols = {}
for ax, (name, d) in zip(axs, (("harmonic", harm), ("hertz0", hertz))):
    gc = float(d["gamma_c"])
    ax.plot(d["path_gamma"] - gc, d["path_lambda_min"], "o", ms=3, mfc="none", label="decimal path")
    ax.plot(d["app_gamma"] - gc, d["app_lambda_min"], ".", ms=4, label="approach states")
    ax.plot([float(d["gamma_plus"]) - gc], [float(d["lambda_plus"])], "r^", label="gamma_c+")
    # label at the left end: the axis multiplier (e.g. 1e-5) sits at the right end
    ax.set_xlabel("gamma - gamma_c", loc="left")
    ax.set(ylabel="lambda_min [k_N]")
    ax.set_title(name, fontsize=8)
    ax.legend(fontsize=6)
    cols.update({f"{name}_path_dgamma": d["path_gamma"] - gc,
                 f"{name}_path_lambda": d["path_lambda_min"],
                 f"{name}_app_dgamma": d["app_gamma"] - gc, f"{name}_app_lambda": d["app_lambda_min"]})
save_figure(fig, "fig_G_3", cols, dict(meta, control="frictionless Hertz N=64 seed 2"),
            caption="lambda_min near gamma_c (Delta gamma_Th = 1e-10): harmonic sample and "
                    "frictionless Hertz control")

# %% [markdown]
# ## The fit behind Fig. 4.3: lambda_min against s = gamma_c - gamma (log–log)
# Power law lambda = A s^beta on 1e-9 <= s <= 1e-7, and with the saddle-node correction
# lambda = A s^beta (1 + B s^{1/2}) on 1e-9 <= s <= 1e-6 (figure `fig_G_3_fit`, not in the
# thesis).  A precursor of the saddle-node kind has beta = 1/2; no precursor, beta ~ 0.  The
# right panel is the rigidity on the approach, which diverges as -s^{-1/2} at a saddle node.

# %%
fig, axs = new_figure(1, 2, figsize=(9, 3.6))
for name, d in (("harmonic", harm), ("hertz0", hertz)):
    f1, f2 = aps.precursor_fits(d)
    axs[0].loglog(d["s"], d["app_lambda_min"], "o", ms=3, label=f"{name}: beta = {f1['beta']:.3f}")
    axs[0].loglog(d["s"], f1["A"] * d["s"] ** f1["beta"], "k-", lw=0.5,
                  label=f"{name}: fit A s^beta")
    axs[1].semilogx(d["s"], d["app_g"] - d["app_g"][0], "o", ms=3, label=name)
    print(f"{name}: gamma_c in ({float(d['gamma_minus']):.11f}, {float(d['gamma_plus']):.11f}]; "
          f"beta(1e-9..1e-7) = {f1['beta']:.4g} +- {f1['beta_err']:.2g}; corrected beta = "
          f"{f2['beta']:.4g} +- {f2['beta_err']:.2g} (B = {f2['B']:.3g}); lambda "
          f"{float(d['lambda_minus']):.4e} -> {float(d['lambda_plus']):.4e}; g "
          f"{float(d['g_minus']):.4e} -> {float(d['g_plus']):.4e}; contacts created "
          f"{int(d['created'])}, broken {int(d['broken'])}; {int(d['trials'])} relaxations")
axs[0].set(xlabel="s = gamma_c - gamma", ylabel="lambda_min [k_N]")
axs[0].legend(fontsize=6)
axs[1].set(xlabel="s = gamma_c - gamma", ylabel="g - g(s_max) [k_N]")
axs[1].legend(fontsize=6)
save_figure(fig, "fig_G_3_fit", {"harmonic_s": harm["s"], "harmonic_lambda": harm["app_lambda_min"],
                                 "harmonic_g": harm["app_g"], "hertz_s": hertz["s"],
                                 "hertz_lambda": hertz["app_lambda_min"], "hertz_g": hertz["app_g"]},
            meta, caption="power-law fit of lambda_min against s = gamma_c - gamma, and g")

# %% [markdown]
# ## Where this leaves the thesis's claims
# The stored verdict of C16 follows.  What to read in the printed fits: in the harmonic model a
# fitted exponent near 0 means lambda_min is flat up to gamma_c- (no (gamma_c - gamma)^{1/2}
# precursor down to s = 1e-9) and the jump at gamma_c comes with broken contacts; the control,
# with the same detector, fits and windows, should give beta near 1/2 and g falling as
# -s^{-1/2}, so that the absence of a precursor in the harmonic model is not a blind spot of
# the analysis.  The mechanism the thesis gives (App. I.3): the harmonic normal stiffness stays
# k_N until the contact opens, so the Hessian changes discontinuously instead of softening as
# (3/2) k_N xi_N^{1/2} -> 0.

# %%
print_claims("C16")
