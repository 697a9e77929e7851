# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Appendix X — Speed against accuracy: a measured atlas of the numerical knobs
#
# Every result of the thesis rests on numerical settings: the time step dt, the force
# threshold F_Th, the strain step Δγ of the finite-difference rigidity, the compression
# increment Φ, the backtracking floor Δγ_Th, the system size N, the eigen/linear solver and the
# relaxer.  This appendix varies one knob at a time on small packings and plots the error of the
# quantity it controls against what it costs (steps, FIRE iterations or wall time).  Every
# figure marks the thesis's setting (red dashed) and the quick scale's (green dotted).  All
# numbers quoted below are printed by the code cells; the measurements live in
# `thesis_repro/studies/appX_atlas.py`.
#
# Packings: Chapter 3 frictionless Hertzian FB snapshots (random start at φ = 0.6, compression
# in increments Φ, intermediate increments relaxed to 1e-10, snapshots to F_Th = 1e-14), friction
# switched on with θ = 0, ξ_T = 0 (Sec. 2.3.2); Chapter 4 knobs use the harmonic model
# (`thesis_harmonic(1)`) on a Hooke packing made the same way.  Wall times are on the machine
# that ran the notebook (2 shared cores when written) and include no numba compilation.
#
# How to read each section: a call measures the knob (one record of the store), a table prints
# what was measured, the figure draws error against the knob and against its cost, and the
# paragraph after it says what the curve means for the thesis's setting.  Wall times are only
# comparable within one figure.

# %%
import numpy as np

from thesis_repro.studies import appX_atlas as atlas
from thesis_repro.app.figures import mark_settings, new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
P = atlas.appx_params(SCALE)
print(f"scale {SCALE!r}: N = {P['n']}, phi = {P['phi']}, k_T/k_N = {P['kt']}")


def measured(name, fn, *args, version=None, **kw):
    """An atlas measurement, one record of the store keyed by the scale's parameters (and the
    reading's version, where it changed)."""
    return atlas.measured(name, SCALE, P, fn, *args, version=version, **kw)


def mark(ax, key):
    mark_settings(ax, *atlas.APPX_MARK[key])


def meta(**kw):
    return {"scale": SCALE, "samples": 1, **kw}


p0 = atlas.fb_packing(P["n"], P["phi"], P["seed"])   # a ch3_packing record

# %% [markdown]
# ## X.1 Time step dt
#
# The thesis integrates with velocity Verlet at dt = 0.01 t0 (Chapter 2) and never varies it;
# the question here is how much of any result depends on that choice.
#
# Chapter 2 measured the velocity-Verlet orders on two-disk contacts.  Here the whole DEM
# packing (Hertz + Hertz-scaled tangential spring k_T = k_N + contact dashpots, Chapter 3
# model) is given random velocities of 1e-2 d/t0 and integrated to T = 2 t0; the error is the
# largest deviation of q from a run with dt_min/8.  Cost = steps.

# %%
r1 = measured("dt", atlas.knob_dt, p0, kt=1.0, dts=P["dts"])
for dt, e, s in zip(r1["dt"], r1["err_q"], r1["steps"]):
    print(f"dt = {dt:<7g} steps = {s:5d}  |q - q_ref|_max = {e:.3e} d")
print(f"fitted global order of q: {r1['order']:.2f}")
fig, (a, b) = new_figure(1, 2)
a.loglog(r1["dt"], r1["err_q"], "o-")
mark(a, "dt")
a.set(xlabel="dt / t0", ylabel="global error of q at T = 2 t0 [d]")
a.legend()
b.loglog(r1["steps"], r1["err_q"], "s-")
b.set(xlabel="cost: steps to T", ylabel="error [d]")
save_figure(fig, "fig_X_1", dict(dt=r1["dt"], err_q=r1["err_q"], steps=r1["steps"],
                                 wall=r1["wall"]), meta(N=P["n"], model="thesis_hertz(1)"))

# %% [markdown]
# The global error of q is first order in dt for the dissipative frictional packing (the
# velocity-dependent dashpots and the rotating-normal history update are first-order globally,
# as Chapter 2 derived for two disks); halving dt halves the error and doubles the cost.
#
# ## X.2 Force threshold F_Th
#
# The thesis stops every relaxation at |F~| < F_Th = 1e-14 k_N d^{3/2} (Sec. 3.2), close to
# double-precision round-off of the largest contact forces.  A looser threshold would make
# every relaxation cheaper; the figure says what it would cost in accuracy of G.
#
# G by step strain Δγ = 1e-6 relaxed to F_Th, against the F_Th = 1e-14 run and against the
# linear-response theory (sparse solve); cost = FIRE iterations of the relaxation.

# %%
r2 = measured("fth", atlas.knob_fth, p0, kt=P["kt"], tols=P["tols"])
for t, e, et, it in zip(r2["F_th"], r2["err_ref"], r2["err_theory"], r2["iterations"]):
    print(f"F_Th = {t:.0e}: |G - G(1e-14)|/G = {e:.2e}, |G - G_theory|/G = {et:.2e}, "
          f"FIRE iterations {it}")
fig, (a, b) = new_figure(1, 2)
a.loglog(r2["F_th"], np.maximum(r2["err_ref"], 1e-16), "o-", label="vs F_Th = 1e-14")
a.loglog(r2["F_th"], r2["err_theory"], "s--", label="vs theory")
mark(a, "fth")
a.set(xlabel="F_Th", ylabel="relative error of G_sim")
a.legend(fontsize=7)
b.semilogy(r2["iterations"], r2["err_theory"], "s-")
b.set(xlabel="cost: FIRE iterations", ylabel="relative error vs theory")
save_figure(fig, "fig_X_2", {k: r2[k] for k in ("F_th", "G", "err_ref", "err_theory",
                                                "iterations", "wall")},
            meta(N=P["n"], kt=P["kt"], dgamma=r2["dgamma"]))

# %% [markdown]
# With Δγ = 1e-6 the strained state starts with forces ~ Δγ |b| ~ 1e-7: a threshold above that
# (1e-6) stops before any relaxation and returns the affine G_A; the error falls roughly as
# F_Th/Δγ until it meets the Δγ truncation (~ 6e-6 relative at Δγ = 1e-6, next figure).
# Below ~1e-10 each decade of F_Th costs more iterations and buys nothing at this Δγ.
#
# (σ along AQS versus F_Th is not measured here; the AQS driver's relaxer knob is X.8.)
#
# ## X.3 Strain step Δγ of the finite-difference rigidity
#
# The simulated rigidity of Eq. (3.18) is a difference quotient, so it has a truncation error
# that grows with Δγ and a relaxation error F_Th/Δγ that grows as Δγ shrinks.  The thesis uses
# Δγ = 1e-6 and states that 1e-6 <= Δγ <= 1e-4 give the same G (Sec. 3.2); the figure shows
# both error branches against the linear-response theory, which has neither.

# %%
r3 = measured("dgamma", atlas.knob_dgamma, p0, kt=P["kt"], dgammas=P["dgammas"])
for dg, e, it, c in zip(r3["dgamma"], r3["err"], r3["iterations"], r3["contacts_changed"]):
    print(f"dgamma = {dg:.0e}: |G_sim - G_theory|/G = {e:.2e} ({it} FIRE iterations, "
          f"{c} contacts changed)")
print(f"optimum dgamma = {r3['dgamma_opt']:.0e} with error {r3['err_opt']:.2e}")
fig, (a, b) = new_figure(1, 2)
a.loglog(r3["dgamma"], r3["err"], "o-", label="measured")
g = np.logspace(-10, -3, 50)
k_lo = r3["err"][0] * r3["dgamma"][0]
k_hi = r3["err"][-1] / r3["dgamma"][-1]
a.loglog(g, k_lo / g, "k:", lw=0.8, label="~ F_Th/Δγ")
a.loglog(g, k_hi * g, "k-.", lw=0.8, label="~ Δγ")
a.plot([r3["dgamma_opt"]], [r3["err_opt"]], "r*", ms=12, label="optimum")
mark(a, "dgamma")
a.set(xlabel="Δγ", ylabel="|G_sim - G_theory| / G_theory", ylim=(1e-9, 1))
a.legend(fontsize=6)
b.loglog(r3["iterations"], r3["err"], "s-")
b.set(xlabel="cost: FIRE iterations", ylabel="relative error")
save_figure(fig, "fig_X_3", {k: r3[k] for k in ("dgamma", "G", "err", "iterations", "wall",
                                                "contacts_changed")},
            meta(N=P["n"], kt=P["kt"], G_theory=r3["G_theory"], dgamma_opt=r3["dgamma_opt"]))

# %% [markdown]
# Small steps are limited by the F_Th floor (the residual forces of both FB states, divided by
# Δγ: error ~ 1/Δγ), large ones by the non-linearity of the response (error ~ Δγ); the thesis's
# Δγ = 1e-6 sits on the truncation branch, a decade above the optimum printed above.
#
# ## X.4 Compression increment Φ
#
# Packings are made by compressing in steps Φ of the area fraction with a relaxation after
# each (Sec. 2.3.2); the thesis uses Φ = 1e-4, the quick scale 1e-2 because preparation
# dominates the cost.  A coarser Φ may land in a different force-balanced state; what matters
# is whether the statistics (G, Z, low-frequency modes) change.

# %%
# version 2: the spectrum of the backbone, rattlers removed with their contacts
r4 = measured("compression", atlas.knob_compression, P["n"], P["seeds"],
              increments=P["increments"], phi=P["phi"], kt=P["kt"], version=2)
for inc in P["increments"]:
    s = r4["increment"] == inc
    print(f"Phi = {inc:.0e}: G = {r4['G'][s]}, Z = {r4['Z'][s]}, omega_min = "
          f"{r4['omega_min'][s]}, fraction omega < 0.1 = {r4['frac_low'][s]}, "
          f"wall {r4['wall'][s].sum():.2f} s")
fig, axs = new_figure(1, 3, figsize=(12, 3.6))
# lines: one per seed; markers: the increment Φ (annotating each point made the labels collide)
inc_marker = dict(zip(sorted(set(r4["increment"].tolist())), "o^sDv<>ph"))
for ax, key, lab in zip(axs, ("G", "Z", "frac_low"),
                        ("G [G*]", "contact number Z", "fraction of modes ω t0 < 0.1")):
    for seed in P["seeds"]:
        s = r4["seed"] == seed
        ax.semilogx(r4["wall"][s], r4[key][s], "-", lw=0.8, label=f"seed {seed}")
    for inc, mk in inc_marker.items():
        s = r4["increment"] == inc
        ax.scatter(r4["wall"][s], r4[key][s], marker=mk, s=18, color="k", label=f"Φ={inc:.0e}")
    ax.set(xlabel="cost: preparation wall time [s]", ylabel=lab)
axs[0].legend(fontsize=6, ncol=2)
save_figure(fig, "fig_X_4", {k: r4[k] for k in ("increment", "seed", "wall", "G", "Z",
                                                "omega_min", "frac_low", "n_rattlers")},
            meta(N=P["n"], samples=len(P["seeds"]), kt=P["kt"],
                 thesis_increment=atlas.APPX_MARK["inc"][0], quick_increment=atlas.APPX_MARK["inc"][1]))

# %% [markdown]
# The compression increment changes the final FB state only when the path crosses a different
# rearrangement near jamming (below φ_J the compression is affine with overlaps removed, so all
# increments follow the same path).  The printed G, Z and low-frequency statistics show, per
# seed, whether the quick scale's Φ = 1e-2 lands in the same state as the finer increments
# (identical numbers: at N = 32 it did for both seeds when this was written) and what the finer
# increments cost.  (The thesis's 1e-4 is run at paper scale, N = 128.)
#
# ## X.5 Backtracking floor Δγ_Th (AQS, App. G)
#
# In the AQS protocol of Chapter 4 a plastic step is undone and retried with a ten times
# smaller step until the step is Δγ_Th; the floor decides how precisely γ_c is known and what
# that costs.  The thesis goes to 1e-10 in App. G; the quick scale stops at 1e-4.

# %%
ph = measured("harmonic_packing", atlas.harmonic_packing, P["n"], P["phi"], P["seed"])
r5 = measured("backtracking", atlas.knob_backtracking, ph, dgamma_in=1e-3, floors=P["floors"])
for fl, gc, e, tr_, w in zip(r5["floor"], r5["gamma_c"], r5["err"], r5["trials"], r5["wall"]):
    print(f"Delta gamma_Th = {fl:.0e}: first gamma_c = {gc:.7f} (|error| {e:.1e}), "
          f"{tr_} trial steps, {w:.2f} s")
fig, (a, b) = new_figure(1, 2)
a.loglog(r5["floor"], np.maximum(r5["err"], 1e-12), "o-")
mark(a, "floor")
a.set(xlabel="Δγ_Th", ylabel="|γ_c - γ_c(finest)|")
a.legend(fontsize=7)
b.loglog(r5["trials"], np.maximum(r5["err"], 1e-12), "s-")
b.set(xlabel="cost: AQS trial steps", ylabel="error of γ_c")
save_figure(fig, "fig_X_5", {k: r5[k] for k in ("floor", "gamma_c", "err", "trials", "wall",
                                                "n_events")},
            meta(N=P["n"], dgamma_in=r5["dgamma_in"], model="thesis_harmonic(1)"))

# %% [markdown]
# Decimal backtracking locates γ_c to about the floor once the floor is below Δγ_in; each
# decade costs roughly the same number of extra trial steps (≤ 10 per event and level).  With
# no backtracking (floor = Δγ_in) the coarse steps can flag a different first event.
#
# ## X.6 System size N
#
# The thesis uses N = 1024 (and N = 128 for Figs. 3.2, 3.9, 3.10 and Chapter 4); the quick
# scale N = 128 or less.  One sample per N, so the curves show cost and sample scatter more
# than a finite-size trend.

# %%
r6 = measured("size", atlas.knob_size, P["sizes"], (P["seed"],), phi=P["phi"], kt=P["kt"])
for k in range(len(r6["N"])):
    print(f"N = {r6['N'][k]:5d}: G = {r6['G'][k]:.4f}, G_NA = {r6['GNA'][k]:.4f}, DOS peak "
          f"omega t0 = {r6['omega_peak'][k]:.3g}, prep {r6['t_prep'][k]:.1f} s, solve "
          f"{r6['t_solve'][k]:.3f} s, dense eig {r6['t_eig'][k]:.3f} s")
fig, axs = new_figure(1, 3)
cost = r6["t_prep"] + r6["t_solve"]
axs[0].loglog(r6["N"], cost, "o-", label="prep + solve")
axs[0].loglog(r6["N"], r6["t_eig"], "s-", label="dense eig")
axs[0].set(xlabel="N", ylabel="cost [s]")
axs[0].legend(fontsize=6)
axs[1].semilogx(r6["N"], r6["G"], "o-", label="G")
axs[1].semilogx(r6["N"], r6["GNA"], "s-", label="G_NA")
mark(axs[1], "N")
axs[1].set(xlabel="N", ylabel="[G*]")
axs[1].legend(fontsize=6)
axs[2].semilogx(r6["N"], r6["omega_peak"], "o-")
axs[2].set(xlabel="N", ylabel="DOS peak ω t0")
save_figure(fig, "fig_X_6", {k: r6[k] for k in ("N", "G", "GA", "GNA", "omega_peak", "t_prep",
                                                "t_solve", "t_eig")},
            meta(N=list(P["sizes"]), kt=P["kt"], phi=P["phi"]))

# %% [markdown]
# One sample per N: G of a single small packing scatters by tens of percent (sample-to-sample
# fluctuations, not a trend); the rotational DOS peak stays at ω ≈ ω_R = (k_T/k_N)^{1/2}/t0 for
# every N.  Preparation dominates the cost and grows faster than N.
#
# ## X.7 Solvers: eig vs eigh vs sparse solve vs shift-invert
#
# The thesis computes the whole spectrum of J and sums the mode expansion (Eq. 3.40); the
# same G_NA follows from one sparse linear solve, and λ_min from a shift-invert iteration.
# The figure compares cost and agreement of the four routes.

# %%
packs = [atlas.fb_packing(n, P["phi"], P["seed"]) for n in P["solver_sizes"]]
r7 = measured("solver", atlas.knob_solver, packs, kt=P["kt"])
for k in range(len(r7["N"])):
    print(f"N = {r7['N'][k]:4d}: sparse solve {r7['t_solve'][k]:.4f} s, eig {r7['t_eig'][k]:.3f} s"
          f" (G_NA rel. diff {r7['err_eig'][k]:.1e}), eigh {r7['t_eigh'][k]:.3f} s "
          f"({r7['err_eigh'][k]:.1e}), shift-invert {r7['t_shift'][k]:.4f} s "
          f"(lambda_min rel. diff {r7['err_shift'][k]:.1e}); J symmetric: {r7['symmetric'][k]}")
fig, (a, b) = new_figure(1, 2)
for key, lab in (("t_solve", "sparse solve"), ("t_eig", "eig (L and R)"), ("t_eigh", "eigh"),
                 ("t_shift", "shift-invert (1 eigenvalue)")):
    a.loglog(r7["N"], r7[key], "o-", label=lab)
a.set(xlabel="N", ylabel="wall time [s]")
a.legend(fontsize=6)
for key, lab in (("err_eig", "eig expansion vs solve"), ("err_eigh", "eigh expansion vs solve"),
                 ("err_shift", "shift-invert λ_min vs eigh")):
    b.loglog(r7["N"], np.maximum(r7[key], 1e-17), "s-", label=lab)
b.set(xlabel="N", ylabel="relative difference")
b.tick_params(axis="x", pad=9)   # keeps the corner x label clear of the lowest y label
b.legend(fontsize=6)
save_figure(fig, "fig_X_7", {k: r7[k] for k in ("N", "t_solve", "t_eig", "t_eigh", "t_shift",
                                                "err_eig", "err_eigh", "err_shift")},
            meta(N=list(P["solver_sizes"]), kt=P["kt"]))

# %% [markdown]
# At ξ_T = 0 (friction just switched on) J is symmetric, so eigh is exact and the left/right
# eig is not needed; the sparse solve gives G_NA to round-off of the expansions at a small
# fraction of their cost, and shift-invert gives λ_min without the dense spectrum.
#
# ## X.8 Relaxer: damped dynamics vs FIRE vs Newton (one AQS step, harmonic model)
#
# The thesis relaxes with damped dynamics; this package uses FIRE followed by Newton with the
# exact kernel Jacobian (Chapter 4's relaxer paragraph).  One AQS step of the harmonic
# packing is relaxed by each method to each threshold, and the rigidity g it gives is compared
# with a reference.

# %%
r8 = measured("relaxer", atlas.knob_relaxer, ph, tols=P["relax_tols"])
for k in range(len(r8["method"])):
    print(f"{r8['method'][k]:12s} F_Th = {r8['tol'][k]:.0e}: {r8['iterations'][k]:7d} iterations, "
          f"{r8['wall'][k]:.4f} s, converged {r8['converged'][k]}, residual "
          f"{r8['residual'][k]:.1e}, |g - g_ref|/g = {r8['err'][k]:.1e}")
fig, (a, b) = new_figure(1, 2)
for meth in ("damped", "fire", "newton", "fire+newton"):
    s = r8["method"] == meth
    a.loglog(r8["wall"][s], r8["residual"][s], "o-", label=meth)
    b.loglog(r8["wall"][s], np.maximum(r8["err"][s], 1e-16), "s-", label=meth)
a.set(xlabel="cost: wall time [s]", ylabel="residual reached")
b.set(xlabel="cost: wall time [s]", ylabel="|g_sim - g_ref| / g_ref")
a.legend(fontsize=6)
save_figure(fig, "fig_X_8", {k: r8[k] for k in ("method", "tol", "wall", "iterations",
                                                "converged", "residual", "g", "err")},
            meta(N=P["n"], dgamma=r8["dgamma"], model="thesis_harmonic(1)",
                 thesis_relaxer="damped", quick_relaxer="fire+newton"))

# %% [markdown]
# Damped dynamics (the thesis's relaxer) needs orders of magnitude more steps than FIRE and
# does not reach 1e-14 within its 2e5-step cap here; Newton converges quadratically once close.
# Newton alone reaches a slightly different FB state (path dependence of the tangential
# history, `thesis_repro/protocols/relax.py`), visible as its g difference above.
