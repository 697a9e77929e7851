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

# %%
import numpy as np

from thesis_repro import ch3
from thesis_repro.figures import new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
P = ch3.parameters(SCALE)
N, PHI, SEEDS = P["n"], max(P["phis"]), P["seeds"]
S = ch3.run(N, P["phis"], (0.0,) + tuple(P["kts"]), SEEDS, increment=P["increment"],
            tol_intermediate=P["tol_intermediate"], spectra=True, rigidity=True, simulate=True,
            hessian=True)
KTS = [k for k in (1e-8, 1e-4, 1.0, 10.0) if k in P["kts"]]

# %%
fig, ax = new_figure(1, len(KTS), figsize=(3 * len(KTS), 3))
cols = {}
for a, kt in zip(ax, KTS):
    c, D = ch3.dos(S, PHI, kt)
    _, Dc = ch3.dos(S, PHI, kt, "hc_")
    _, Dl = ch3.dos(S, PHI, kt, "hl_")
    dl = max(np.abs(np.sort(r["hc_lam"]) - np.sort(r["lam"])).max() / np.abs(r["lam"]).max()
             for (ph, k, s), r in S.items() if ph == PHI and k == kt)
    om = np.concatenate(ch3.pooled(S, PHI, kt, "omega")[0])
    oh = np.concatenate(ch3.pooled(S, PHI, kt, "omega", "hl_")[0])
    print(f"k_T/k_N={kt:g}: contact reading max |lam_H - lam|/max|lam| = {dl:.1e}; literal "
          f"reading median omega_H/omega = {np.median(oh) / np.median(om):.3f}")
    a.loglog(c[D > 0], D[D > 0], "ko", label="D (J)")
    a.loglog(c[Dc > 0], Dc[Dc > 0], "r^", mfc="none", label="D_H contact")
    a.loglog(c[Dl > 0], Dl[Dl > 0], "bs", mfc="none", label="D_H literal")
    a.set_title(f"k_T/k_N={kt:g}")
    a.set_xlabel("omega [1/t0]")
    a.set_ylabel("D(omega) [t0]")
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
# equals the contact-stiffness effective Hessian to round-off at *every* k_T (printed above), so
# D = D_H identically: the difference shown in Fig. 3.8(c, d) for k_T >= k_N cannot come from the
# history terms of J, which vanish there.  The literal-constant reading differs from D at *every*
# k_T — already in the translational band (k_N versus (3/2) k_N xi_N^{1/2}, printed frequency
# ratio), contradicting panels (a, b).  Neither reading reproduces C11 as stated.  Fig. 3.8 can
# only show a genuine Jacobian-vs-Hessian difference for states with xi_T != 0 (e.g. packings
# compressed with friction, or sheared states), which are not the states of Chapter 3.
