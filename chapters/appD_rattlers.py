# %% [markdown]
# # Appendix D — rattlers: DOS with and without them (Fig. D.1), participation ratio (Fig. D.2)
#
# Rattlers: iterated removal with Z_Th = 2 (App. D.1, `thesis_repro.rattlers`).  DOS of M^{-1}J
# with all 3N modes and with the rattler dof removed (normalised by the modes of the matrix
# analysed); p(omega) of Eq. (D.2) with the 1/N guide line.  Claim C13: rattler removal removes
# the lowest modes, rattler modes have p ~ 1/N.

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
META = dict(N=N, samples=len(SEEDS), scale=SCALE, phi=PHI, z_th=2)
KT2 = [k for k in (1e-8, 1e-4) if k in P["kts"]]

# %%
fig1, ax1 = new_figure(1, len(KT2), figsize=(4 * len(KT2), 3))
fig2, ax2 = new_figure(1, len(KT2), figsize=(4 * len(KT2), 3))
c1, c2 = {}, {}
for a1, a2, kt in zip(np.atleast_1d(ax1), np.atleast_1d(ax2), KT2):
    c, D = ch3.dos(S, PHI, kt)
    _, Dn = ch3.dos(S, PHI, kt, "nr_")
    _, pw = ch3.binned(S, PHI, kt, "p")
    a1.loglog(c[D > 0], D[D > 0], "ro", label="all")
    a1.loglog(c[Dn > 0], Dn[Dn > 0], "b^", label="rattlers removed")
    a2.loglog(c[pw > 0], pw[pw > 0], "ko-")
    a2.axhline(1 / N, ls="--", color="gray")
    for a in (a1, a2):
        a.set_title(f"k_T/k_N={kt:g}")
        a.set_xlabel("omega [1/t0]")
    a1.set_ylabel("D(omega) [t0]")
    a2.set_ylabel("participation ratio p (dashed: 1/N)")
    c1[f"D_{kt:g}"], c1[f"Dnr_{kt:g}"], c2[f"p_{kt:g}"] = D, Dn, pw
np.atleast_1d(ax1)[0].legend()
c1["omega"] = c2["omega"] = c
save_figure(fig1, "fig_D_1", c1, META, caption="DOS with and without rattlers (Z_Th = 2)")
save_figure(fig2, "fig_D_2", c2, META, caption="participation ratio p of the modes per bin")

# %%
nrat = [int(r["rattler"].sum()) for (ph, k, s), r in S.items() if ph == PHI and k == KT2[0]]
excl = [int((~r["included"]).sum()) for (ph, k, s), r in S.items() if ph == PHI and k == KT2[0]]
pmin = [float(np.min(r["p"][r["included"]])) * N for (ph, k, s), r in S.items()
        if ph == PHI and k == KT2[0]]
print(f"rattlers per sample (Z_Th = 2): {nrat}; excluded (lambda <= 1e-12) modes per sample: "
      f"{excl}; smallest p_n of included modes (units 1/N): {np.round(pmin, 2)}")

# %% [markdown]
# **Verdict.**  The rattlers of these packings (prepared frictionless, friction switched on at
# xi_T = 0) are mostly grains without any contact: their three modes are exact zero modes
# (lambda = 0, hence excluded) with p = 1/N, and removing them leaves the included spectrum
# unchanged apart from the normalisation (printed counts above).  The thesis's rattler modes at
# omega t0 ~ 1e-6 and 1e-3 (Fig. D.2a) — grains with one or two contacts — do not appear at this
# N and preparation; where rattler-dominated modes exist they are localised (p_n <= 3/N,
# `validation/test_ch3_dos.py::test_C13_rattler_modes_localised`).
