# %% [markdown]
# # Chapter 3 — Hertzian Jacobian, density of states and linear-response rigidity
#
# Regenerates Figs. 3.2–3.13 of the thesis.  Conventions (SPEC §3): frequencies are
# omega = sqrt(lambda) with lambda the eigenvalues of **M^{-1} J** (true vibrational frequencies,
# footnote 1 of Sec. 3.2); D(omega) on the thesis's 60 logarithmic bins
# omega^(s+1) = omega^(s) + 2^s 8.67e-18 / t0, normalised by all 3N modes; modes with
# lambda t0^2/m <= 1e-12 excluded; omega_R = (k_T/k_N)^{1/2}/t0.  Units: d = m = k_N = 1,
# t0 = 1, G* = k_N d^{1/2}.
#
# Packings: frictionless FB states (one compression path per seed), friction switched on with
# theta = 0, xi_T = 0 (already force balanced).  The theory G uses the sparse direct solve of
# J u = b; the simulated G (Eq. 3.18) uses a step strain 1e-6 relaxed with **FIRE** to F_Th:
# the thesis's damped dynamics is far too slow (more than 2e6 steps after a 1e-6 step at N = 64),
# FIRE needs 1e3–1e5 iterations and stops at the same FB criterion.

# %%
import numpy as np

from thesis_repro import ch3
from thesis_repro.cached import cached
from thesis_repro.figures import new_figure, save_figure, scale_from_env
from thesis_repro.runner import progress_wanted

SCALE = scale_from_env()
P = ch3.parameters(SCALE)
N, PHIS, KTS, SEEDS = P["n"], P["phis"], P["kts"], P["seeds"]
PHI = max(PHIS)
S = ch3.run(N, PHIS, (0.0,) + tuple(KTS), SEEDS, increment=P["increment"],
            tol_intermediate=P["tol_intermediate"], spectra=True, rigidity=True, simulate=True,
            hessian=True, progress=progress_wanted())   # ETA per sample on the terminal
META = dict(N=N, samples=len(SEEDS), scale=SCALE, phi=PHI, frequencies="M^-1 J")
print(f"scale={SCALE}: N={N}, phi={PHIS}, k_T/k_N={KTS}, seeds={SEEDS}")

# %% [markdown]
# ## Fig. 3.2 — affine and non-affine displacements of a step strain (N, seed 1, k_T/k_N = 1e-4)

# %%
r = S[(PHI, 1e-4, SEEDS[0])]
xy = r["positions"][:, :2] % float(r["L"])
ua = r["u_aff"].reshape(-1, 3)
un = r["u_sim"].reshape(-1, 3)
un = un - un.mean(0)
fig, ax = new_figure(1, 2, figsize=(9, 4))
ax[0].quiver(xy[:, 0], xy[:, 1], ua[:, 0], ua[:, 1], angles="xy")
ax[0].set_title("(a) affine  dq/dgamma")
ax[1].quiver(xy[:, 0], xy[:, 1], un[:, 0], un[:, 1], angles="xy")
ax[1].set_title("(b) non-affine (simulation)")
for a in ax:
    a.set_aspect("equal")
    a.set_xlabel("x [d]")
    a.set_ylabel("y [d]")
save_figure(fig, "fig_3_2", dict(x=xy[:, 0], y=xy[:, 1], ua_x=ua[:, 0], ua_y=ua[:, 1],
                                 un_x=un[:, 0], un_y=un[:, 1]), {**META, "kt": 1e-4},
            caption="affine and non-affine displacement per unit strain [d] of a step strain, "
                    "k_T/k_N = 1e-4, seed 1")

# %% [markdown]
# ## Fig. 3.3 — typical right eigenvectors (rotational, coupled/translational, translational)

# %%
from thesis_repro import matrices as mx, modes as md  # noqa: E402
from thesis_repro.model import thesis_hertz  # noqa: E402

packs = ch3.prepare_packings(N, PHIS, SEEDS[:1], increment=P["increment"],
                             tol_intermediate=P["tol_intermediate"])
p = ch3.with_friction(packs[(SEEDS[0], PHI)])
TARGETS = {kt: (np.sqrt(kt), 1.3e-2, 1.0) for kt in (1e-8, 1e-4)}


def selected_modes():
    """{kt: [(omega, unit right eigenvector (N, 3)) of the mode nearest each target]}."""
    out = {}
    for kt, targets in TARGETS.items():
        mo = md.eigenmodes(mx.jacobian(p, thesis_hertz(kt)), md.mass_vector(p))
        R = mo.unit_right()
        om = mo.omega
        out[kt] = []
        for target in targets:
            n_ = int(np.nanargmin(np.abs(np.log(np.where(mo.included(), om, np.nan) / target))))
            out[kt].append((float(om[n_]), R[:, n_].reshape(-1, 3)))
    return out


# one record of the result store (computed once; loaded by later runs and `thesis-repro figures`)
MODES = cached("ch3_fig33_modes", {**ch3.sample_params(N, PHI, 0.0, SEEDS[0], {}, P["increment"],
                                                        P["tol_intermediate"], PHIS),
                                   "targets": {f"{k:g}": v for k, v in TARGETS.items()}},
               selected_modes)
fig, ax = new_figure(2, 3, figsize=(11, 7), sharex=True, sharey=True)
cols = {}
# one colour scale for all panels (unit eigenvectors), symmetric about 0
vmax = max(float(np.abs(v[:, 2]).max()) for kt in TARGETS for _, v in MODES[kt])
for row, kt in enumerate(TARGETS):
    for c, (w, v) in enumerate(MODES[kt]):
        xy = p.q[:, :2] % p.L
        sc = ax[row, c].scatter(xy[:, 0], xy[:, 1], c=v[:, 2], cmap="coolwarm", s=30,
                                vmin=-vmax, vmax=vmax)
        ax[row, c].quiver(xy[:, 0], xy[:, 1], v[:, 0], v[:, 1], angles="xy")
        ax[row, c].set_title(f"k_T/k_N={kt:g}, omega={w:.2g} [1/t0]")
        ax[row, c].set_aspect("equal")
        if row == 1:
            ax[row, c].set_xlabel("x [d]")
        if c == 0:
            ax[row, c].set_ylabel("y [d]")
        cols[f"kt{kt:g}_w{w:.3g}_Rx"] = v[:, 0]
        cols[f"kt{kt:g}_w{w:.3g}_Ry"] = v[:, 1]
        cols[f"kt{kt:g}_w{w:.3g}_Rl"] = v[:, 2]
fig.colorbar(sc, ax=ax.ravel().tolist(), shrink=0.8,
             label="rotational component R_theta of the unit eigenvector")
save_figure(fig, "fig_3_3", cols, {**META, "samples": 1},
            caption="right eigenvectors near omega_R, 1.3e-2 and 1 [1/t0]: arrows translation, "
                    "colour rotation; seed 1")

# %% [markdown]
# ## Figs. 3.4 and 3.5 — psi^T, psi^R and D(omega) at phi = 0.90

# %%
show = [k for k in (1e-8, 1e-4, 1.0, 10.0) if k in KTS]
fig4, ax4 = new_figure(1, len(show), figsize=(3 * len(show), 3))
fig5, ax5 = new_figure(1, len(show), figsize=(3 * len(show), 3))
c4, c5 = {}, {}
for a4, a5, kt in zip(ax4, ax5, show):
    c, pt = ch3.binned(S, PHI, kt, "psi_t")
    _, pr = ch3.binned(S, PHI, kt, "psi_r")
    _, D = ch3.dos(S, PHI, kt)
    occ = (pt + pr) > 0
    a4.semilogx(c[occ], pt[occ], "rs-", label="psi^T")
    a4.semilogx(c[occ], pr[occ], "bo-", label="psi^R")
    a5.loglog(c[D > 0], D[D > 0], "ko-")   # minor-label rule of log axes: figures.tidy_log_axes
    for a in (a4, a5):
        a.set_title(f"k_T/k_N={kt:g}")
        a.set_xlabel("omega [1/t0]")
    a4.set_ylabel("participation psi^T, psi^R")
    a5.set_ylabel("D(omega) [t0]")
    c4[f"psiT_{kt:g}"], c4[f"psiR_{kt:g}"], c5[f"D_{kt:g}"] = pt, pr, D
ax4[0].legend()
c4["omega"] = c5["omega"] = c
save_figure(fig4, "fig_3_4", c4, META,
            caption=f"translational and rotational participation psi^T, psi^R per bin, phi = {PHI}")
save_figure(fig5, "fig_3_5", c5, META, caption=f"density of states D(omega) of M^-1 J, phi = {PHI}")

# %% [markdown]
# ## Fig. 3.6 — scaling omega_R D(omega) vs omega/omega_R, and Fig. 3.7 — frictionless DOS

# %%
fig, ax = new_figure()
c6 = {}
for kt in [k for k in KTS if k <= 1e-2]:
    c, D = ch3.dos(S, PHI, kt)
    wR = np.sqrt(kt)
    m = (D > 0) & (c / wR > 0.1) & (c / wR < 10)
    ax.loglog(c[m] / wR, wR * D[m], "o-", label=f"{kt:g}")
    c6[f"x_{kt:g}"], c6[f"wRD_{kt:g}"] = c[m] / wR, wR * D[m]
ax.set_xlabel("omega/omega_R")
ax.set_ylabel("omega_R D(omega)")
ax.legend(title="k_T/k_N")
save_figure(fig, "fig_3_6", c6, META, caption="scaling collapse omega_R D vs omega/omega_R")

fig, ax = new_figure()
c, D0 = ch3.dos(S, PHI, 0.0)
_, D0nr = ch3.dos(S, PHI, 0.0, "nr_")
ax.loglog(c[D0 > 0], D0[D0 > 0], "ro", label="all modes")
ax.loglog(c[D0nr > 0], D0nr[D0nr > 0], "b^", label="rattlers removed")
ax.legend()
ax.set_xlabel("omega [1/t0]")
ax.set_ylabel("D(omega) [t0]")
save_figure(fig, "fig_3_7", dict(omega=c, D=D0, D_no_rattlers=D0nr),
            {**META, "matrix": "frictionless Hessian, 2N translational dof"},
            caption="frictionless DOS with and without rattlers")

# %% [markdown]
# ## Fig. 3.8 — D (Jacobian) vs D_H (effective Hessian, App. E)
# Both readings of Eq. (E.2) are drawn: contact stiffnesses (identical to J when xi_T = 0 — the
# curves coincide) and the literal constants k_N, k_T.  See `appE_effective_hessian.py`.

# %%
fig, ax = new_figure(1, len(show), figsize=(3 * len(show), 3))
c8 = {}
for a, kt in zip(ax, show):
    c, D = ch3.dos(S, PHI, kt)
    _, Dc = ch3.dos(S, PHI, kt, "hc_")
    _, Dl = ch3.dos(S, PHI, kt, "hl_")
    a.loglog(c[D > 0], D[D > 0], "ko", label="D (J)")
    a.loglog(c[Dc > 0], Dc[Dc > 0], "r^", mfc="none", label="D_H contact")
    a.loglog(c[Dl > 0], Dl[Dl > 0], "bs", mfc="none", label="D_H literal")
    a.set_title(f"k_T/k_N={kt:g}")
    a.set_xlabel("omega [1/t0]")
    a.set_ylabel("D(omega) [t0]")
    c8[f"D_{kt:g}"], c8[f"DHc_{kt:g}"], c8[f"DHl_{kt:g}"] = D, Dc, Dl
ax[0].legend()
c8["omega"] = c
save_figure(fig, "fig_3_8", c8, META,
            caption="DOS of the Jacobian D vs effective Hessian D_H (App. E, both readings)")

# %% [markdown]
# ## Fig. 3.9 — non-affine displacement: simulation (LHS of 3.40) vs mode sum (RHS), N, seed 1

# %%
PHI9 = PHI
r = S[(PHI9, 1e-4, SEEDS[0])]
mass = np.tile([1.0, 1.0, 0.5], N)   # only used for the centre-of-mass frame below
u_sim = r["u_sim"].copy()
diam = r["diam"]
m_i = np.repeat(diam ** 2, 3) * np.tile([1.0, 1.0, 0.5], N)
for a_ in (0, 1):
    u_sim[a_::3] -= np.sum(m_i[a_::3] * u_sim[a_::3]) / np.sum(m_i[a_::3])
u_eig = r["u_eigen"]
fig, ax = new_figure()
ax.plot(u_sim, "ko", ms=3, label="simulation (3.12-3.13)")
ax.plot(u_eig, "r.", ms=2, label="mode sum (3.40, J)")
ax.set_xlabel("component index (3.35 order)")
ax.set_ylabel("non-affine displacement per strain [d]")
ax.legend()
err = np.linalg.norm(u_sim - u_eig) / np.linalg.norm(u_eig)
save_figure(fig, "fig_3_9", dict(u_sim=u_sim, u_modes=u_eig), {**META, "samples": 1, "kt": 1e-4},
            caption="non-affine displacement: simulation vs mode sum, k_T/k_N = 1e-4, seed 1")
print(f"Fig 3.9: ||u_sim - u_modes|| / ||u_modes|| = {err:.2e}")

# %% [markdown]
# ## Figs. 3.10–3.12 — theory vs simulated G, G vs k_T, G_NA vs phi

# %%
fig10, ax10 = new_figure()
fig12, ax12 = new_figure()
c10, c12 = {"phi": np.array(PHIS)}, {"phi": np.array(PHIS)}
for kt in KTS:
    gt = [ch3.per_seed(S, ph, kt, "G_direct").mean() for ph in PHIS]
    gs = [ch3.per_seed(S, ph, kt, "G_sim").mean() for ph in PHIS]
    gna = [ch3.per_seed(S, ph, kt, "GNA_direct").mean() for ph in PHIS]
    gna_e = [ch3.per_seed(S, ph, kt, "GNA_direct").std(ddof=1) / np.sqrt(len(SEEDS))
             for ph in PHIS]
    ax10.plot(PHIS, gs, "o-", label=f"{kt:g} simulation")
    ax10.plot(PHIS, gt, "x--", color=ax10.lines[-1].get_color(), label=f"{kt:g} theory")
    ax12.errorbar(PHIS, gna, yerr=gna_e, fmt="o-", label=f"{kt:g}")
    c10[f"Gth_{kt:g}"], c10[f"Gsim_{kt:g}"], c12[f"GNA_{kt:g}"] = gt, gs, gna
ax10.set_xlabel("phi")
ax10.set_ylabel("G/G*")
ax10.legend(fontsize=6, ncol=2, title="k_T/k_N", title_fontsize=6)
ax12.axhline(0, color="k", lw=0.5)
ax12.set_xlabel("phi")
ax12.set_ylabel("G_NA/G*")
ax12.legend(title="k_T/k_N", fontsize=6)
save_figure(fig10, "fig_3_10", c10, META,
            caption="shear modulus: simulation (Eq. 3.18) vs theory (Eq. 3.41, direct solve)")
save_figure(fig12, "fig_3_12", c12, META,
            caption="non-affine part G_NA vs phi (mean and standard error over samples)")

fig, ax = new_figure()
c11 = {"kt": np.array(KTS)}
for ph in PHIS:
    g = [ch3.per_seed(S, ph, kt, "G_sim").mean() for kt in KTS]
    g0 = ch3.per_seed(S, ph, 0.0, "G_sim").mean()
    ax.semilogx(KTS, g, "o-", label=f"phi={ph}")
    ax.axhline(g0, ls=":", color=ax.lines[-1].get_color())
    c11[f"G_{ph}"] = g
    c11[f"G0_{ph}"] = [g0]
ax.set_xlabel("k_T/k_N")
ax.set_ylabel("G/G* (dotted: frictionless)")
ax.legend()
save_figure(fig, "fig_3_11", c11, META, caption="simulated G vs k_T/k_N; dotted: frictionless G")

# %% [markdown]
# ## Fig. 3.13 — Region I / II contributions at k_T/k_N = 1e-8, phi = 0.90

# %%
gI = ch3.per_seed(S, PHI, 1e-8, "GNA_I")
gII = ch3.per_seed(S, PHI, 1e-8, "GNA_II")
gNA = ch3.per_seed(S, PHI, 1e-8, "GNA_eigen")
fig, ax = new_figure()
x = np.arange(len(gI))
ax.plot(x, gI, "bo", label="g_NA^I")
ax.plot(x, gII, "rs", label="g_NA^II")
ax.plot(x, gNA, "k+", ms=10, label="g_NA")
ax.set_xlabel("sample index")
ax.set_ylabel("non-affine contribution [G*]")
ax.legend()
save_figure(fig, "fig_3_13", dict(sample=x, gI=gI, gII=gII, gNA=gNA), META,
            caption=f"Region I and II contributions to G_NA, k_T/k_N = 1e-8, phi = {PHI}")

# %% [markdown]
# ## Verdicts (numbers computed above; the validation suite asserts them)

# %%
rows = []
for (ph, kt, s), r in sorted(S.items()):
    rows.append((ph, kt, s, float(r["G_direct"]), float(r["G_sim"]),
                 float(r.get("G_thesis_339", np.nan)), float(r.get("G_thesis_C", np.nan))))
rows = np.array(rows)
rel = np.abs(rows[:, 3] - rows[:, 4]) / np.abs(rows[:, 4])
print(f"C7: theory (direct solve) vs simulation: max relative difference {rel.max():.2e} over "
      f"{len(rows)} samples")
fr = rows[rows[:, 1] > 0]
for kt in KTS:
    sel = fr[fr[:, 1] == kt]
    e339 = np.abs(sel[:, 5] - sel[:, 4]) / np.abs(sel[:, 4])
    eC = np.abs(sel[:, 6] - sel[:, 4]) / np.abs(sel[:, 4])
    print(f"   k_T/k_N={kt:g}: thesis J~ (3.38-3.39) max rel. error {e339.max():.2e}; "
          f"J~ of App. C (C.8-C.10) {eC.max():.2e}")
for ph in PHIS:
    print(f"C10/C8 phi={ph}: G(0)={ch3.per_seed(S, ph, 0.0, 'G_direct').mean():.5g}, "
          f"G(1e-8)={ch3.per_seed(S, ph, 1e-8, 'G_direct').mean():.5g}, "
          f"G(1e-4)={ch3.per_seed(S, ph, 1e-4, 'G_direct').mean():.5g}")
print(f"C10: g_I/g_NA at k_T=1e-8, phi={PHI}: {np.round(gI / gNA, 10)}")

# C2: peak of D(omega) per sample from a kernel density on ln omega (bandwidth h = 0.1), not a
# bin centre; mean +- standard deviation over samples
from thesis_repro import estimators as es
for kt in [k for k in KTS if k <= 1e-4]:
    wR = np.sqrt(kt)
    om, _ = ch3.pooled(S, PHI, kt, "omega")
    pk = [es.dos_peak(o[o < 10 * wR], es.KDE_BANDWIDTH) / wR for o in om]
    m, sd, _, n = es.mean_se(pk)
    print(f"C2 k_T/k_N={kt:g}: peak of D at omega/omega_R = {m:.3f} +- {sd:.3f} (N={N}, {n} samples)")
# C9: sign change of G_NA per phi on the fine scan k_T/k_N = 1 ... 5, one zero crossing per
# compression path (seed), mean +- standard error over the independent paths (thesis: 2.0)
from thesis_repro.scales import CH3_SCAN_KTS
SC = ch3.run(N, PHIS, CH3_SCAN_KTS, SEEDS, increment=P["increment"],
             tol_intermediate=P["tol_intermediate"], spectra=False, rigidity=True,
             expansions=False)
for ph in PHIS:
    ks = [es.zero_crossing(np.array(CH3_SCAN_KTS), np.array(
          [float(SC[(ph, float(k), s)]["GNA_direct"]) for k in CH3_SCAN_KTS])) for s in SEEDS]
    m, sd, se, n = es.mean_se(ks)
    print(f"C9 phi={ph}: G_NA = 0 at k_T/k_N = {m:.3f} +- {se:.3f} (s.e., {n} paths; thesis 2.0)")

# %% [markdown]
# **Measured verdicts at quick scale** (N = 128, 3 samples; the printed lines above carry the
# numbers):
#
# * C2 reproduces: the peak of D(omega) (kernel density on ln omega, h = 0.1, per sample) lies at
#   omega/omega_R = 1.13 +- 0.01 (sd over 3 samples, N = 128) at both k_T/k_N = 1e-8 and 1e-4
#   (printed above), in the rotational band (psi^R ~ 1); h = 0.05 / 0.2 give 1.15 / 1.09.
# * C3 (N = 128, 3 samples; cumulative scaled count per 3N modes on 0.1 < omega/omega_R < 2
#   against k_T/k_N = 1e-8): at 1e-4 max |dC| = 0.0000 (tolerance 0.016); at 1e-2 0.037 against
#   a tolerance of 0.020 — exact below the bottom of the translational band (omega/omega_R <
#   0.31), not above it.  Partly reproduced at this N.
# * C4 (N = 128): min omega_II / max omega_I = 160 (1e-8: gap), 1.62 (1e-4: still a gap; the
#   thesis has overlap from 1e-6 at N = 1024 — the lowest translational mode scales as 1/L),
#   0.25 (1e-2: overlap); merged at >= 1.  The gap at 1e-8 spans omega t0 = 2.1e-4 ... 3.4e-2 and
#   contains the thesis's split omega_c t0 = 1e-2.
# * C5 reproduces.  C6 (N = 128): Region II cumulative count shifts by 0.0000 at 1e-4 and by
#   0.043 of the modes at 1e-2 (sample tolerance 0.017): almost, not exactly, independent.
# * C7 reproduces with the **direct linear response** (J u = b, or equivalently the
#   eigen-expansion of J itself), to the relative difference printed above.  The thesis's
#   printed J~ formula agrees at k_T/k_N = 1e-8 but fails at larger k_T (errors printed above,
#   both the 3.38–3.39 and the App. C variants).
# * C8, C10, C12 reproduce.  C9: G_NA changes sign at k_T/k_N = 2.34 +- 0.31 (phi = 0.86) and
#   2.11 +- 0.11 (phi = 0.90), standard errors over 3 independent compression paths (printed
#   above); both contain the thesis's 2.0 within 3 s.e.
# * C11: see `appE_effective_hessian.py` — not reproducible as stated.
