# %% [markdown]
# # Appendix E — effective Hessian D_H versus the Jacobian DOS D (Fig. 3.8)
#
# Eq. (E.2) leaves the stiffnesses open for the Hertz model (SPEC §3).  Two readings:
#
# * **contact**: k_N -> (3/2) k_N xi_N^{1/2}, k_T -> k_T xi_N^{1/2} (the contact stiffnesses);
# * **literal**: the constants k_N, k_T as printed.
#
# With xi_T = 0 — the state right after friction is switched on from the frictionless FB state,
# which is already force balanced — the contact reading equals J *exactly* (the history terms of
# App. B are the only non-Hessian part of J).  Claim C11 (Fig. 3.8): D ~ D_H for k_T/k_N <= 1e-4,
# different for k_T/k_N >= 1.
#
# Why the question matters: a Hessian exists only for forces that derive from an energy.  The
# tangential spring of Chapter 3 stores a history xi_T, so its Jacobian J is not symmetric in
# general, and the thesis argues that the eigenvalue analysis of J (not of a Hessian) is needed
# for large k_T/k_N.  Fig. 3.8 is its evidence: D of J against D_H of an "effective Hessian"
# that keeps the contact stiffnesses but drops the history terms.

# %%
from thesis_repro.studies import ch3_spectra as ch3
from thesis_repro.app.figures import dos_panel, new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
P, S = ch3.samples(SCALE)   # the Chapter-3 samples (records of the store)
N, PHI, SEEDS = P["n"], max(P["phis"]), P["seeds"]
KTS = [k for k in (1e-8, 1e-4, 1.0, 10.0) if k in P["kts"]]

# %% [markdown]
# Per k_T/k_N: how far the contact reading's eigenvalues are from those of J (relative to the
# largest), and the ratio of median frequencies of the literal reading to J's — then the DOS of
# all three, as in Fig. 3.8 (filled: J; open: the two readings of D_H).

# %%
fig, ax = new_figure(1, len(KTS), figsize=(3 * len(KTS), 3))
cols = {}
for a, kt in zip(ax, KTS):
    c, D = ch3.dos(S, PHI, kt)
    _, Dc = ch3.dos(S, PHI, kt, "hc_")
    _, Dl = ch3.dos(S, PHI, kt, "hl_")
    h = ch3.hessian_readings(S, PHI, kt)
    print(f"k_T/k_N={kt:g}: contact reading max |lam_H - lam|/max|lam| = {h['contact']:.1e}; "
          f"literal reading median omega_H/omega = {h['literal']:.3f}")
    dos_panel(a, c, [(D, "ko", dict(label="D (J)")),
                     (Dc, "r^", dict(mfc="none", label="D_H contact")),
                     (Dl, "bs", dict(mfc="none", label="D_H literal"))], title=f"k_T/k_N={kt:g}")
    cols[f"D_{kt:g}"], cols[f"DHc_{kt:g}"], cols[f"DHl_{kt:g}"] = D, Dc, Dl
ax[0].legend()
cols["omega"] = c
save_figure(fig, "fig_3_8", cols, dict(N=N, samples=len(SEEDS), scale=SCALE, phi=PHI,
                                       readings="contact and literal"),
            caption="DOS of the Jacobian D vs effective Hessian D_H (Eq. E.2, contact and "
                    "literal readings)")

# %% [markdown]
# **What Fig. 3.8 can and cannot mean.**  With the thesis's protocol (friction switched on at
# xi_T = 0 from the frictionless FB state; no relaxation moves the grains) J is symmetric and
# equals the contact-stiffness effective Hessian at *every* k_T (to the printed difference), so
# D = D_H identically: the difference shown in Fig. 3.8(c, d) for k_T >= k_N cannot come from the
# history terms of J, which vanish there.  The literal-constant reading differs from D at *every*
# k_T — already in the translational band (k_N versus (3/2) k_N xi_N^{1/2}, printed frequency
# ratio), contradicting panels (a, b).  Where the printed numbers show both, neither reading
# reproduces C11 as stated.  Fig. 3.8 can
# only show a genuine Jacobian-vs-Hessian difference for states with xi_T != 0 (e.g. packings
# compressed with friction, or sheared states), which are not the states of Chapter 3.
#
# The stored verdict of C11 (validation/test_ch3_dos.py, on the same samples):

# %%
print_claims("C11")
