# %% [markdown]
# # Appendix D — rattlers: DOS with and without them (Fig. D.1), participation ratio (Fig. D.2)
#
# A rattler is a grain that is not held by the contact network: it carries no stress and its
# modes are localised on it.  App. D asks whether the low-frequency end of the Chapter-3 DOS,
# Region I in particular, is made of such grains.  Rattlers are found by iterated removal with
# Z_Th = 2 (App. D.1, `thesis_repro.analysis.rattlers`): every grain with at most Z_Th contacts is
# removed, the coordination numbers are recounted without it, and this repeats until no new
# rattler appears.
#
# Fig. D.1 draws the DOS of M^{-1}J with all 3N modes and of the backbone, the rattlers removed
# with their contacts (each normalised by the modes of the matrix analysed; a rattler touching
# the backbone no longer stiffens its neighbours, so the backbone keeps its two translations
# as exact zero modes); Fig. D.2 the participation ratio p(omega) of
# Eq. (D.2) per bin with the 1/N guide line — a mode on a single grain has p = 1/N, an extended
# mode p of order 1.  Claim C13: rattler removal removes the lowest modes, and rattler modes
# have p ~ 1/N.  The thesis finds rattler modes at omega t0 ~ 1e-6 and 1e-3 (Fig. D.2a) and a
# "doubling pair" between Regions I and II.

# %%
from thesis_repro.studies import ch3_spectra as ch3
from thesis_repro.app.figures import dos_panel, new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
P, S = ch3.samples(SCALE)   # the Chapter-3 samples (records of the store)
N, PHI, SEEDS = P["n"], max(P["phis"]), P["seeds"]
META = dict(N=N, samples=len(SEEDS), scale=SCALE, phi=PHI, z_th=2)
KT2 = [k for k in (1e-8, 1e-4) if k in P["kts"]]

# %%
fig1, ax1 = new_figure(1, len(KT2), figsize=(4 * len(KT2), 3), squeeze=False)
fig2, ax2 = new_figure(1, len(KT2), figsize=(4 * len(KT2), 3), squeeze=False)
c1, c2 = {}, {}
for a1, a2, kt in zip(ax1[0], ax2[0], KT2):
    c, D = ch3.dos(S, PHI, kt)
    _, Dn = ch3.dos(S, PHI, kt, "nr_")
    _, pw = ch3.binned(S, PHI, kt, "p")
    dos_panel(a1, c, [(D, "ro", dict(label="all")), (Dn, "b^", dict(label="rattlers removed"))],
              title=f"k_T/k_N={kt:g}")
    dos_panel(a2, c, [(pw, "ko-", {})], title=f"k_T/k_N={kt:g}",
              ylabel="participation ratio p (dashed: 1/N)")
    a2.axhline(1 / N, ls="--", color="gray")
    c1[f"D_{kt:g}"], c1[f"Dnr_{kt:g}"], c2[f"p_{kt:g}"] = D, Dn, pw
ax1[0][0].legend()
c1["omega"] = c2["omega"] = c
save_figure(fig1, "fig_D_1", c1, META, caption="DOS with and without rattlers (Z_Th = 2)")
save_figure(fig2, "fig_D_2", c2, META, caption="participation ratio p of the modes per bin")

# %% [markdown]
# How many rattlers there are, how many modes the lambda t0^2/m <= 1e-12 cut excludes, and how
# localised the most localised included mode is (p_n N = 1: a single grain):

# %%
rc = ch3.rattler_counts(S, PHI, KT2[0])
print(f"rattlers per sample (Z_Th = 2): {rc['rattlers']}; excluded (lambda <= 1e-12) modes per "
      f"sample: {rc['excluded']}; smallest p_n of included modes (units 1/N): "
      f"{[round(x, 2) for x in rc['p_min_N']]}")

# %% [markdown]
# **Where we differ.**  The rattlers of our packings (prepared frictionless, friction switched
# on at xi_T = 0) are grains whose counts are printed above; a grain without any contact has
# three exact zero modes (lambda = 0, hence excluded) with p = 1/N, so removing it leaves the
# included spectrum unchanged apart from the normalisation.  Whether the thesis's rattler modes
# at omega t0 ~ 1e-6 and 1e-3 (grains with one or two contacts) appear at this N and
# preparation is read from Fig. D.1; the localisation of rattler-dominated modes is tested in
# `validation/test_ch3_dos.py::test_C13_rattler_modes_localised`, whose stored verdict is:

# %%
print_claims("C13")
