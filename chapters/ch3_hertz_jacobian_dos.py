# %% [markdown]
# # Chapter 3 — Hertzian Jacobian, density of states and linear-response rigidity
#
# Chapter 3 of the thesis asks what sets the shear modulus of a jammed packing of frictional
# disks with a Hertzian normal force and a tangential spring.  A tangential spring makes the
# force depend on the contact's history, so the forces are not the gradient of an energy and
# the linear response is governed by the **Jacobian** J = -dF/dq (Eqs. 3.25–3.35), which is
# not symmetric.  The thesis expands the non-affine response in the left and right
# eigenvectors of J (Eq. 3.40) and obtains the rigidity G = G_A + G_NA (Eq. 3.41): an affine
# part and a non-affine part that is a sum over modes weighted by the inverse eigenvalues.
#
# The chapter then reads the spectrum: the density of states D(omega) splits into a
# low-frequency rotational band (Region I) around omega_R = (k_T/k_N)^{1/2}/t0 and a
# translational band (Region II); the bands merge for k_T/k_N >= 1; and only the translational
# modes carry G_NA.  This notebook regenerates Figs. 3.2–3.13 and quotes the stored verdicts
# of claims C2–C12.
#
# Conventions (SPEC §3): frequencies are omega = sqrt(lambda) with lambda the eigenvalues of
# **M^{-1} J** (true vibrational frequencies, footnote 1 of Sec. 3.2); D(omega) on the thesis's
# 60 logarithmic bins omega^(s+1) = omega^(s) + 2^s 8.67e-18 / t0, normalised by all 3N modes;
# modes with lambda t0^2/m <= 1e-12 excluded.  Units: d = m = k_N = 1, t0 = 1, G* = k_N d^{1/2}.
#
# Packings: frictionless force-balanced states (one compression path per seed), friction
# switched on with theta = 0, xi_T = 0 (already force balanced).  The theory G uses the sparse
# direct solve of J u = b; the simulated G (Eq. 3.18) a step strain 1e-6 relaxed with **FIRE**
# to F_Th = 1e-14: the thesis's damped dynamics is far too slow (more than 2e6 steps after a
# 1e-6 step at N = 64), FIRE needs 1e3–1e5 iterations and stops at the same criterion.
#
# Where we differ: the quick scale has N = 128 and 3 samples, the thesis N = 1024 and 10; the
# lowest translational frequency scales as 1/L, so the gap between Regions I and II closes at a
# larger k_T/k_N here than in the thesis (C4).

# %%
from thesis_repro.studies import ch3_spectra as ch3
from thesis_repro.app.figures import (
    dos_panel, new_figure, quiver_field, rotation_vlim, save_figure, scale_from_env)
from thesis_repro.app.report import print_claims
from thesis_repro.app.runner import progress_wanted   # ETA per sample on the runner's terminal

SCALE = scale_from_env()
P, S = ch3.samples(SCALE, progress=progress_wanted())   # every sample: a record of the store
N, PHIS, KTS, SEEDS = P["n"], P["phis"], P["kts"], P["seeds"]
PHI = max(PHIS)
SHOW = [k for k in (1e-8, 1e-4, 1.0, 10.0) if k in KTS]   # the four panels of Figs. 3.4, 3.5, 3.8
META = dict(N=N, samples=len(SEEDS), scale=SCALE, phi=PHI, frequencies="M^-1 J")
print(f"scale={SCALE}: N={N}, phi={PHIS}, k_T/k_N={KTS}, seeds={SEEDS}")
# Figs. 3.2, 3.9 and 3.10 are N = 128 with five samples in the thesis (the `small` grid; at
# the quick scale the same records as the main grid)
PS = ch3.parameters(SCALE, "small")
SS = ch3.block_samples(SCALE, "small", progress=progress_wanted())
META_S = dict(META, N=PS["n"], samples=len(PS["seeds"]))
print(f"small grid: N={PS['n']}, seeds={PS['seeds']}")

# %% [markdown]
# **Two grids.**  The thesis draws its spectra (Figs. 3.3–3.8, 3.11–3.13) at N = 1024 with ten
# samples, and its step-strain figures (Figs. 3.2, 3.9, 3.10) at N = 128 with five.  At the
# paper scale this chapter reads the records of both grids: the N = 1024 one holds the spectra,
# the effective Hessian, the eigen-expansion and the direct G at every phi, but no simulated
# step strain; the N = 128 one holds the simulated G beside the theory at every jammed point.
# At the quick scale both are the same N = 128 grid.  Below jamming (phi 0.83–0.84 on some
# paths) a packing has no rigid backbone: its record says why, and it has no G.
#
# ## Fig. 3.2 — affine and non-affine displacements of a step strain
#
# Sec. 3.2 defines the rigidity by a step strain Delta gamma: every grain is first moved
# affinely, dq = (y Delta gamma, 0, 0), then relaxed back to force balance; the relaxation is
# the non-affine displacement.  Panel (a) is the affine field (shear direction only), panel
# (b) the non-affine field per unit strain of the simulation, for the first sample at
# k_T/k_N = 1e-4.  The thesis shows the same at N = 128, with the non-affine arrows magnified
# 50 times more than the affine ones: the non-affine field is small but disordered, and it
# is what lowers G below its affine part G_A.

# %%
F = ch3.step_strain_fields(SS, PHI, 1e-4, PS["seeds"][0])
x, y = F["xy"][:, 0], F["xy"][:, 1]
fig, ax = new_figure(1, 2, figsize=(9, 4))
quiver_field(ax[0], x, y, F["affine"], title="(a) affine  dq/dgamma", xlabel="x [d]")
quiver_field(ax[1], x, y, F["nonaffine"], title="(b) non-affine (simulation)", xlabel="x [d]")
save_figure(fig, "fig_3_2", dict(x=x, y=y, ua_x=F["affine"][:, 0], ua_y=F["affine"][:, 1],
                                 un_x=F["nonaffine"][:, 0], un_y=F["nonaffine"][:, 1]),
            {**META_S, "samples": 1, "kt": 1e-4},
            caption="affine and non-affine displacement per unit strain [d] of a step strain, "
                    "k_T/k_N = 1e-4, seed 1")

# %% [markdown]
# ## Fig. 3.3 — typical right eigenvectors
#
# The thesis picks three modes per k_T/k_N: one near omega_R (rotational), one at
# omega t0 = 1.3e-2 (between the bands) and one at omega t0 = 1 (translational).  Arrows are the
# translational components (R^x, R^y) of the unit right eigenvector, colour the rotational
# component R^l.  The thesis reads the mode near omega_R as rotational (colour, short
# arrows), the one at omega t0 = 1 as translational, and the one between as mixed.  It draws
# these at N = 1024; here the packing of the first seed at the run's scale.

# %%
M3 = ch3.fig33_modes(SCALE)
x, y = M3["xy"][:, 0], M3["xy"][:, 1]
vlim = rotation_vlim(*(v for kt in ch3.FIG33_KTS for _, v in M3[kt]))
fig, ax = new_figure(2, 3, figsize=(11, 7), sharex=True, sharey=True)
cols = {}
for row, kt in enumerate(ch3.FIG33_KTS):
    for c, (w, v) in enumerate(M3[kt]):
        sc = quiver_field(ax[row, c], x, y, v, vlim=vlim, size=30, xlabel="x [d]",
                          title=f"k_T/k_N={kt:g}, omega={w:.2g} [1/t0]")
        ax[row, c].set_xlabel("x [d]" if row == 1 else "")
        ax[row, c].set_ylabel("y [d]" if c == 0 else "")
        cols.update({f"kt{kt:g}_w{w:.3g}_R{k}": v[:, i] for i, k in enumerate("xyl")})
fig.colorbar(sc, ax=ax.ravel().tolist(), shrink=0.8,
             label="rotational component R_theta of the unit eigenvector")
save_figure(fig, "fig_3_3", cols, {**META, "samples": 1},
            caption="right eigenvectors near omega_R, 1.3e-2 and 1 [1/t0]: arrows translation, "
                    "colour rotation; seed 1")

# %% [markdown]
# ## Figs. 3.4 and 3.5 — participation psi^T, psi^R and D(omega) at phi = 0.90
#
# The translational participation psi_n^T = sum_i |R^x|^2 + |R^y|^2 and the rotational
# psi_n^R = 1 - psi_n^T (Eqs. 3.51–3.52) of each right eigenvector, averaged per frequency bin
# (Eqs. 3.53–3.54), say which motion a band is made of.  The thesis finds psi^R ~ 1 at low
# omega for k_T/k_N < 1e-4 (Region I), psi^T ~ 1 at high omega (Region II), and mixing for
# k_T/k_N >= 1.  D(omega) shows the same split: a rotational band that moves up with
# (k_T/k_N)^{1/2} and a translational band almost independent of k_T/k_N (claims C4, C5, C6).

# %%
fig4, ax4 = new_figure(1, len(SHOW), figsize=(3 * len(SHOW), 3))
fig5, ax5 = new_figure(1, len(SHOW), figsize=(3 * len(SHOW), 3))
c4, c5 = {}, {}
for a4, a5, kt in zip(ax4, ax5, SHOW):
    c, pt = ch3.binned(S, PHI, kt, "psi_t")
    _, pr = ch3.binned(S, PHI, kt, "psi_r")
    _, D = ch3.dos(S, PHI, kt)
    occ = (pt + pr) > 0
    a4.semilogx(c[occ], pt[occ], "rs-", label="psi^T")
    a4.semilogx(c[occ], pr[occ], "bo-", label="psi^R")
    a4.set(title=f"k_T/k_N={kt:g}", xlabel="omega [1/t0]", ylabel="participation psi^T, psi^R")
    dos_panel(a5, c, [(D, "ko-", {})], title=f"k_T/k_N={kt:g}")
    c4[f"psiT_{kt:g}"], c4[f"psiR_{kt:g}"], c5[f"D_{kt:g}"] = pt, pr, D
ax4[0].legend()
c4["omega"] = c5["omega"] = c
save_figure(fig4, "fig_3_4", c4, META,
            caption=f"translational and rotational participation psi^T, psi^R per bin, phi = {PHI}")
save_figure(fig5, "fig_3_5", c5, META, caption=f"density of states D(omega) of M^-1 J, phi = {PHI}")

# %% [markdown]
# The measured gap between the bands, the peak position and the independence of Region II:

# %%
print_claims("C4", "C5", "C6")

# %% [markdown]
# ## Fig. 3.6 — scaling omega_R D(omega) against omega/omega_R, and Fig. 3.7 — frictionless DOS
#
# Because the weight of Region I, the integral of D over the band, hardly depends on k_T/k_N,
# the thesis scales the band by omega_R (its footnote 2): omega_R D(omega) against
# omega/omega_R collapses for k_T/k_N <= 1e-2 with a peak near omega/omega_R = 1 (claims C2,
# C3).  Fig. 3.7 is the frictionless reference (the 2N translational dof of the Hessian) with
# and without rattlers (App. D): without friction there is no rotational band.

# %%
fig, ax = new_figure()
c6 = {}
for kt in [k for k in KTS if k <= 1e-2]:
    c, D = ch3.dos(S, PHI, kt)
    wR = kt ** 0.5
    m = (D > 0) & (c / wR > 0.1) & (c / wR < 10)
    ax.loglog(c[m] / wR, wR * D[m], "o-", label=f"{kt:g}")
    c6[f"x_{kt:g}"], c6[f"wRD_{kt:g}"] = c[m] / wR, wR * D[m]
ax.set(xlabel="omega/omega_R", ylabel="omega_R D(omega)")
ax.legend(title="k_T/k_N")
save_figure(fig, "fig_3_6", c6, META, caption="scaling collapse omega_R D vs omega/omega_R")

fig, ax = new_figure()
c, D0 = ch3.dos(S, PHI, 0.0)
_, D0nr = ch3.dos(S, PHI, 0.0, "nr_")
dos_panel(ax, c, [(D0, "ro", dict(label="all modes")),
                  (D0nr, "b^", dict(label="rattlers removed"))])
ax.legend()
save_figure(fig, "fig_3_7", dict(omega=c, D=D0, D_no_rattlers=D0nr),
            {**META, "matrix": "frictionless Hessian, 2N translational dof"},
            caption="frictionless DOS with and without rattlers")

# %%
print_claims("C2", "C3")

# %% [markdown]
# ## Fig. 3.8 — D (Jacobian) against D_H (effective Hessian, App. E)
#
# The thesis compares the Jacobian's DOS with that of a symmetric "Hessian" and concludes that
# they differ visibly only for k_T >= k_N (claim C11).  Its Hessian (Eq. E.2) leaves the
# stiffnesses open, so both readings are drawn: contact stiffnesses (identical to J when
# xi_T = 0 — the curves coincide) and the literal constants k_N, k_T.  See
# `appE_effective_hessian.py` for which reading the verdict uses and why C11 is not
# reproducible as stated.

# %%
fig, ax = new_figure(1, len(SHOW), figsize=(3 * len(SHOW), 3))
c8 = {}
for a, kt in zip(ax, SHOW):
    c, D = ch3.dos(S, PHI, kt)
    _, Dc = ch3.dos(S, PHI, kt, "hc_")
    _, Dl = ch3.dos(S, PHI, kt, "hl_")
    dos_panel(a, c, [(D, "ko", dict(label="D (J)")),
                     (Dc, "r^", dict(mfc="none", label="D_H contact")),
                     (Dl, "bs", dict(mfc="none", label="D_H literal"))], title=f"k_T/k_N={kt:g}")
    c8[f"D_{kt:g}"], c8[f"DHc_{kt:g}"], c8[f"DHl_{kt:g}"] = D, Dc, Dl
ax[0].legend()
c8["omega"] = c
save_figure(fig, "fig_3_8", c8, META,
            caption="DOS of the Jacobian D vs effective Hessian D_H (App. E, both readings)")

# %%
print_claims("C11")

# %% [markdown]
# ## Fig. 3.9 — non-affine displacement: simulation (LHS of Eq. 3.40) against the mode sum (RHS)
#
# Eq. (3.40) writes the non-affine response of the step strain as a sum over the Jacobian's
# modes.  Its left side is the simulated relaxation (Eqs. 3.12–3.13) in the centre-of-mass
# frame, its right side the mode sum; the thesis plots both component by component in the
# order of Eq. (3.35) for one N = 128 sample and finds them on top of each other.  The printed
# relative difference is what our sample gives (the simulation stops at F_Th, so it is not 0).

# %%
U = ch3.nonaffine_vs_modes(SS, PHI, 1e-4, PS["seeds"][0])
fig, ax = new_figure()
ax.plot(U["u_sim"], "ko", ms=3, label="simulation (3.12-3.13)")
ax.plot(U["u_modes"], "r.", ms=2, label="mode sum (3.40, J)")
ax.set(xlabel="component index (3.35 order)", ylabel="non-affine displacement per strain [d]")
ax.legend()
save_figure(fig, "fig_3_9", dict(u_sim=U["u_sim"], u_modes=U["u_modes"]),
            {**META_S, "samples": 1, "kt": 1e-4},
            caption="non-affine displacement: simulation vs mode sum, k_T/k_N = 1e-4, seed 1")
print(f"Fig 3.9: ||u_sim - u_modes|| / ||u_modes|| = {U['rel']:.2e}")

# %% [markdown]
# ## Figs. 3.10–3.12 — theory against simulated G, G against k_T/k_N, G_NA against phi
#
# Fig. 3.10 is the chapter's main result: the theory G of Eq. (3.41) against the simulated G of
# the step strain (Eq. 3.18) over phi and k_T/k_N (claim C7).  Fig. 3.11 shows G against
# k_T/k_N: independent of k_T/k_N below 1e-4 and continuous to the frictionless value
# (dotted) as k_T -> 0 (C8); its thesis footnote 3 adds that G(phi, k_T/k_N) does not factorize
# as G0(phi) g(k_T/k_N) (C12).  Fig. 3.12: the non-affine part G_NA is negative for small
# k_T/k_N, about zero near k_T/k_N = 2 and positive above (C9; the sign change is located on a
# finer k_T/k_N scan in the validation suite, one crossing per compression path).  We compute
# the theory by the direct sparse solve J u = b, which equals the eigen-
# expansion of J itself; the thesis's printed closed form for the modified Jacobian J~
# (Eqs. 3.38–3.39, App. C) agrees only at small k_T (see the C7 record and
# `appC_rigidity_derivation.py`).

# %%
Gth = ch3.rigidity_table(SS, PS["phis"], KTS, "G_direct")
Gsim = ch3.rigidity_table(SS, PS["phis"], KTS, "G_sim")
GNA = ch3.rigidity_table(S, PHIS, KTS, "GNA_direct", err=True)
fig10, ax10 = new_figure()
fig12, ax12 = new_figure()
for kt in KTS:
    ax10.plot(PS["phis"], Gsim[kt], "o-", label=f"{kt:g} simulation")
    ax10.plot(PS["phis"], Gth[kt], "x--", color=ax10.lines[-1].get_color(),
              label=f"{kt:g} theory")
    ax12.errorbar(PHIS, GNA[kt][0], yerr=GNA[kt][1], fmt="o-", label=f"{kt:g}")
ax10.set(xlabel="phi", ylabel="G/G*")
ax10.legend(fontsize=6, ncol=2, title="k_T/k_N", title_fontsize=6)
ax12.axhline(0, color="k", lw=0.5)
ax12.set(xlabel="phi", ylabel="G_NA/G*")
ax12.legend(title="k_T/k_N", fontsize=6)
c10 = {"phi": PS["phis"]}
for k in KTS:
    c10.update({f"Gth_{k:g}": Gth[k], f"Gsim_{k:g}": Gsim[k]})
save_figure(fig10, "fig_3_10", c10, META_S,
            caption="shear modulus: simulation (Eq. 3.18) vs theory (Eq. 3.41, direct solve)")
save_figure(fig12, "fig_3_12", {"phi": PHIS, **{f"GNA_{k:g}": GNA[k][0] for k in KTS}}, META,
            caption="non-affine part G_NA vs phi (mean and standard error over samples)")

# the simulated G where the grid has the step strain (quick scale); at N = 1024 the theory's
# direct solve, which equals it (Fig. 3.10, C7)
G11_KEY = "G_sim" if all("G_sim" in r for r in S.values() if r.get("jammed", True)) \
    else "G_direct"
G11 = ch3.rigidity_table(S, PHIS, tuple(KTS) + (0.0,), G11_KEY)
fig, ax = new_figure()
for i, ph in enumerate(PHIS):
    ax.semilogx(KTS, [G11[k][i] for k in KTS], "o-", label=f"phi={ph}")
    ax.axhline(G11[0.0][i], ls=":", color=ax.lines[-1].get_color())
ax.set(xlabel="k_T/k_N", ylabel=f"G/G* ({G11_KEY}; dotted: frictionless)")
ax.legend()
c11 = {"kt": KTS}
for i, ph in enumerate(PHIS):
    c11.update({f"G_{ph}": [G11[k][i] for k in KTS], f"G0_{ph}": [G11[0.0][i]]})
save_figure(fig, "fig_3_11", c11, {**META, "G": G11_KEY},
            caption=f"G ({'simulated' if G11_KEY == 'G_sim' else 'theory, direct solve'}) vs "
                    f"k_T/k_N; dotted: frictionless G")

# %%
print_claims("C7", "C8", "C9", "C12")

# %% [markdown]
# ## Fig. 3.13 — Region I and Region II contributions at k_T/k_N = 1e-8, phi = 0.90
#
# With a clear gap between the bands at k_T/k_N = 1e-8 the thesis splits the mode sum of G_NA
# at omega_c t0 = 1e-2 (Eqs. 3.55–3.56) and finds, against its expectation, that the
# rotational Region I contributes almost nothing: the rigidity is set by the translational
# modes (claim C10).  Each point is one sample.

# %%
gI, gII = ch3.per_seed(S, PHI, 1e-8, "GNA_I"), ch3.per_seed(S, PHI, 1e-8, "GNA_II")
gNA = ch3.per_seed(S, PHI, 1e-8, "GNA_eigen")
x = list(range(len(gI)))
fig, ax = new_figure()
ax.plot(x, gI, "bo", label="g_NA^I")
ax.plot(x, gII, "rs", label="g_NA^II")
ax.plot(x, gNA, "k+", ms=10, label="g_NA")
ax.set(xlabel="sample index", ylabel="non-affine contribution [G*]")
ax.legend()
save_figure(fig, "fig_3_13", dict(sample=x, gI=gI, gII=gII, gNA=gNA), META,
            caption=f"Region I and II contributions to G_NA, k_T/k_N = 1e-8, phi = {PHI}")

# %%
print_claims("C10")

# %% [markdown]
# ## Where this chapter stands
#
# The verdicts above are read from the validation summary (`thesis-repro validate` or
# `reproduce`), whose tests in `validation/test_ch3_*.py` compute them from the same stored
# samples; a notebook run before the validation prints "not yet computed".  Each record says
# what was measured, against which tolerance and why; Chapter 5 collects them claim by claim
# under the thesis's conclusions.
