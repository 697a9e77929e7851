# %% [markdown]
# # Chapter 4 — harmonic frictional grains under athermal quasistatic shear
#
# Model: Hooke normal force k_N xi_N n (Eq. 4.8), linear tangential spring -k_T xi_T (Eq. 4.9)
# with the projection of Eq. (4.10), k_T/k_N = 1, phi = 0.90, drag eta_D = 1, no slip.
# AQS (Sec. 4.2): step strain Delta gamma_in = 1e-4, relaxation to F_Th = 1e-14 k_N d at every
# step (relaxer: FIRE to 1e-9 then Newton with the exact sparse kernel Jacobian — not the
# thesis's damped dynamics, which stalls above F_Th, see the relaxer benchmark), plastic events
# by the criterion of Sec. 4.4 and decimal backtracking.
# Theory: g = g_A + g_NA (Eqs. 4.42–4.48) by a sparse solve with the Hessian of Eq. (4.20) and
# with the exact kernel Jacobian; sigma_th of Eq. (4.51); lambda_min of the Hessian.

# %%
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np
from thesis_repro import ch4_runs as runs
from thesis_repro.figures import new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
spec = runs.quick_spec(SCALE)
coarse = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
fine, fine_events, _ = runs.branch_run("harmonic", spec.n, spec.seed, spec.gamma_max, 1e-8,
                                       coarse)
R = coarse.records
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0,
            relaxer="fire+newton")

# %% [markdown]
# **Relaxer and criterion of every figure.** Every FB state of this chapter (all figures) comes
# from FIRE to |F~| < 1e-9 followed by a Newton polish with the exact sparse kernel Jacobian to
# F_Th = 1e-14 (`relax_to_fb(method="fire+newton")`), not from the thesis's damped dynamics.
# A uniform translation of all grains changes neither r_ij nor xi_T, so it is an exact zero mode
# (C21) and FB states are compared modulo it: FIRE's velocity mixing v <- (1 - a) v + a |v| F^ does
# not conserve momentum with two masses, so FIRE states differ from the damped-dynamics state by a
# rigid translation (3.4e-7 d after a 1e-4 strain step) and by 2.6e-11 d after removing it (the
# target 1e-10 d). These two numbers are not computed here: N = 128, seed 1, measured by
# `tests/benchmarks/test_aqs_speed.py::test_bench_aqs_step` (extra_info; see its docstring and
# the README's relaxer table). Plastic steps use the thesis's criterion (`AQSConfig` default
# `plastic_criterion="thesis"`); the opt-in `"rearrangement"` criterion of `thesis_repro.aqs` is
# not used in this chapter.

# %%
print(f"relaxer of all states: {coarse.config.relaxer}; plastic criterion: "
      f"{coarse.config.plastic_criterion}")

# %% [markdown]
# ## Fig. 4.1 — stress–strain curve, simulation and theory (Delta gamma_Th = Delta gamma_in)
# Claim C14: sigma_th agrees with sigma except at plastic events.

# %%
fig, ax = new_figure()
ax.plot(R["gamma"], R["sigma"], "o", ms=2, label="simulation")
ax.plot(R["gamma"], R["sigma_th"], "-", lw=0.8, label="theory (Eq. 4.51, Hessian)")
ax.set_xlabel("gamma"); ax.set_ylabel("sigma [k_N]"); ax.legend()
save_figure(fig, "fig_4_1", dict(gamma=R["gamma"], sigma=R["sigma"], sigma_th=R["sigma_th"]),
            meta, caption="stress-strain curve, simulation and theory, Delta gamma_Th = 1e-4")
ok = (R["event"] == 0) & (R["created"] == 0) & (R["broken"] == 0) & (R["affine_broken"] == 0)
ok[0] = False
err = np.abs(R["sigma_th"] - R["sigma"])
print(f"smooth steps: {ok.sum()} of {len(ok) - 1}; max|sigma_th - sigma| there {err[ok].max():.2e}"
      f"; at events {err[R['event'] > 0].min():.2e} .. {err[R['event'] > 0].max():.2e}")

# %% [markdown]
# ## Fig. 4.2 — dependence on Delta gamma_Th (1e-4 vs 1e-8)

# %%
fig, ax = new_figure()
ax.plot(R["gamma"], R["sigma"], "o", ms=2, label="Delta gamma_Th = 1e-4")
ax.plot(fine["gamma"], fine["sigma"], "^", ms=2, label="Delta gamma_Th = 1e-8")
ax.set_xlabel("gamma"); ax.set_ylabel("sigma [k_N]"); ax.legend()
save_figure(fig, "fig_4_2", dict(gamma=fine["gamma"], sigma=fine["sigma"]), meta,
            caption="stress-strain curve for Delta gamma_Th = 1e-4 and 1e-8")

# %% [markdown]
# ## Figs. 4.3 / 4.7 — lambda_min and g near the events (Delta gamma_Th = 1e-8)
# Claim C16: no precursor; lambda_min and g jump at gamma_c.

# %%
fig, axs = new_figure(1, 2)
for ev in fine_events:
    gc = ev["scalars"][1]
    sel = np.abs(fine["gamma"] - gc) < 3e-4
    axs[0].plot(fine["gamma"][sel] - gc, fine["lambda_min"][sel], "o", ms=3,
                label=f"gamma_c = {gc:.6f}")
    axs[1].plot(fine["gamma"][sel] - gc, fine["g_th"][sel], "o", ms=3, mfc="none",
                label=f"theory, gamma_c = {gc:.6f}")
    axs[1].plot(fine["gamma"][sel] - gc, fine["g_sim"][sel], ".", ms=3,
                label=f"simulation, gamma_c = {gc:.6f}")
    print(f"gamma_c = {gc:.10f}: lambda_min {ev['scalars'][6]:.6e} -> {ev['scalars'][7]:.6e}, "
          f"g {ev['scalars'][4]:.5f} -> {ev['scalars'][5]:.5f}, contacts created "
          f"{len(ev['created'])}, broken {len(ev['broken'])}")
axs[0].set_xlabel("gamma - gamma_c"); axs[0].set_ylabel("lambda_min [k_N]")
axs[1].set_xlabel("gamma - gamma_c"); axs[1].set_ylabel("g [k_N]")
axs[0].legend(fontsize=6); axs[1].legend(fontsize=6)
save_figure(fig, "fig_4_3", dict(gamma=fine["gamma"], lambda_min=fine["lambda_min"],
                                 g_th=fine["g_th"], g_sim=fine["g_sim"]), meta,
            caption="lambda_min and g near each resolved event, Delta gamma_Th = 1e-8")

# %% [markdown]
# ## Fig. 4.9-like — rigidity along the path (one sample at quick scale)

# %%
fig, ax = new_figure()
ax.plot(R["gamma"][ok], R["g_sim"][ok], ".", ms=2, label="simulation (forward difference)")
ax.plot(R["gamma"], R["g_th"], "-", lw=0.8, label="theory, Hessian")
ax.plot(R["gamma"], R["g_th_jac"], "--", lw=0.8, label="theory, kernel Jacobian")
ax.set_xlabel("gamma"); ax.set_ylabel("g [k_N]"); ax.legend()
save_figure(fig, "fig_4_9", dict(gamma=R["gamma"], g_sim=R["g_sim"], g_th=R["g_th"],
                                 g_th_jac=R["g_th_jac"]), meta,
            caption="rigidity g along the AQS path: simulation vs theory")
print(f"max |g_H - g_J| = {np.nanmax(np.abs(R['g_th'] - R['g_th_jac'])):.2e} k_N "
      "(the projection's history term dropped by App. I)")

# %% [markdown]
# ## Figs. 4.4–4.6 — modes and displacements at the first resolved event (Delta gamma_Th = 1e-8)
# Thesis: N = 1024; here the quick-scale N = 128 sample. Fig. 4.4: eigenvector of lambda_min at
# gamma_c- and gamma_c+ (arrows: x, y components; colour: rotational component l). Fig. 4.5: the
# non-affine relaxation rate |dq/dgamma> at gamma_c+ from the theory (sparse solve with the Hessian,
# Eq. 4.37) and from the simulation, [q(gamma_c+ + 1e-8) - q(gamma_c+)] / 1e-8 minus the affine
# part (y, 0, 0) and the rigid translation. Fig. 4.6: the non-affine displacement across the event,
# q(gamma_c+) - q(gamma_c-) minus the affine step.

# %%
import thesis_repro as tr
from thesis_repro import aqs, rigidity as rg
from thesis_repro.relaxers import relax_to_fb
from thesis_repro.cached import cached

model = runs.model_for("harmonic")
ev = fine_events[0]
pm, pp = aqs.unpack_state(ev, "minus_"), aqs.unpack_state(ev, "plus_")


def _quiver(ax, p, vec, scale, title, vlim):
    """Arrows: x, y components; colour: rotational component (one scale +-vlim per figure)."""
    v = vec.reshape(p.n, 3)
    x = np.mod(p.q[:, 0] - p.q[:, 1] * p.gamma, p.L)     # Lees–Edwards frame folded into the box
    y = np.mod(p.q[:, 1], p.L)
    sc = ax.scatter(x, y, s=8, c=v[:, 2], cmap="coolwarm", vmin=-vlim, vmax=vlim)
    ax.quiver(x, y, v[:, 0], v[:, 1], angles="xy", scale_units="xy", scale=1.0 / scale, width=0.004)
    ax.set_aspect("equal"); ax.set_title(title, fontsize=8)
    ax.set_xlabel("x - gamma y (mod L) [d]"); ax.set_ylabel("y [d]")
    return sc


def _vlim(*vecs):
    return max(max(float(np.abs(v.reshape(-1, 3)[:, 2]).max()) for v in vecs), 1e-300)


def _rm_translation(p, u):
    u = u.reshape(p.n, 3).copy()
    u[:, :2] -= (p.mass @ u[:, :2]) / p.mass.sum()
    return u.ravel()


lm, vm = rg.lambda_min(pm, model, return_vector=True)
lp, vp = rg.lambda_min(pp, model, return_vector=True)
fig, axs = new_figure(1, 2, figsize=(9, 4))
_quiver(axs[0], pm, vm, 3 * pm.L / 10, f"gamma_c-: lambda_min = {lm:.4f} [k_N]", _vlim(vm, vp))
sc = _quiver(axs[1], pp, vp, 3 * pp.L / 10, f"gamma_c+: lambda_min = {lp:.4f} [k_N]",
             _vlim(vm, vp))
fig.colorbar(sc, ax=list(axs), shrink=0.8, label="rotational component l of the eigenvector")
save_figure(fig, "fig_4_4", dict(minus_vec=vm, plus_vec=vp), dict(meta, gamma_minus=pm.gamma,
                                                                   gamma_plus=pp.gamma),
            caption=f"eigenvector of lambda_min at gamma_c- = {pm.gamma:.8f} and gamma_c+ = "
                    f"{pp.gamma:.8f}")
print(f"Fig. 4.4: overlap |<v(gamma_c-)|v(gamma_c+)>| = {abs(vm @ vp):.3f} (1 = same mode); "
      f"lambda_min {lm:.5f} -> {lp:.5f}")

r_th = rg.rigidity(pp, model, matrix="hessian", stress="sym")
u_th = _rm_translation(pp, r_th.u)


def _strained(p, dgamma=1e-8):
    q = p.copy()
    tr.step_strain(q, dgamma)
    assert relax_to_fb(q, model, tr.F_TH).converged
    return q


# the relaxed strained state is one record of the result store (loaded by later runs)
q2 = cached("ch4_fig45_strained", {"spec": spec, "gamma_plus": float(pp.gamma), "dgamma": 1e-8},
            _strained, pp)
du = (q2.q - pp.q) / 1e-8
du[:, 0] -= pp.q[:, 1]                                  # affine rate (y_i, 0, 0)
u_sim = _rm_translation(pp, du.ravel())
fig, axs = new_figure(1, 2, figsize=(9, 4))
_quiver(axs[0], pp, u_th, 10 * pp.L / 100 / max(np.abs(u_th).max(), 1e-30) * 0.5,
        "theory |dq/dgamma>", _vlim(u_th, u_sim))
sc = _quiver(axs[1], pp, u_sim, 10 * pp.L / 100 / max(np.abs(u_th).max(), 1e-30) * 0.5,
             "simulation", _vlim(u_th, u_sim))
fig.colorbar(sc, ax=list(axs), shrink=0.8, label="rotational component dl/dgamma [d]")
save_figure(fig, "fig_4_5", dict(theory=u_th, simulation=u_sim), dict(meta, gamma=pp.gamma),
            caption=f"non-affine relaxation rate at gamma_c+ = {pp.gamma:.8f}: theory vs "
                    "simulation")
rel = np.linalg.norm(u_sim - u_th) / np.linalg.norm(u_th)
r_j = rg.rigidity(pp, model, matrix="jacobian", stress="sym")
u_j = _rm_translation(pp, r_j.u)
rel_j = np.linalg.norm(u_sim - u_j) / np.linalg.norm(u_j)
print(f"Fig. 4.5: |u_sim - u_th| / |u_th| = {rel:.2e} with the Hessian theory, {rel_j:.2e} with the "
      f"exact kernel Jacobian (they differ by the projection's history term, App. I)")

dq = pp.q - pm.q
dq[:, 0] -= (pp.gamma - pm.gamma) * pm.q[:, 1]
dqc = _rm_translation(pm, dq.ravel())
fig, ax = new_figure()
sc = _quiver(ax, pp, dqc, 0.5 * pp.L / 10 / max(np.abs(dqc).max(), 1e-30),
             "non-affine displacement at gamma_c", _vlim(dqc))
fig.colorbar(sc, ax=ax, shrink=0.8, label="rotational component Delta l [d]")
save_figure(fig, "fig_4_6", dict(dq=dqc), dict(meta, gamma_minus=pm.gamma, gamma_plus=pp.gamma),
            caption="non-affine displacement across the first resolved plastic event")
nrm = np.linalg.norm(dqc.reshape(-1, 3)[:, :2], axis=1)
print(f"Fig. 4.6: max |Delta q_c| = {nrm.max():.2e} d, participation "
      f"{(nrm ** 2).sum() ** 2 / (pp.n * (nrm ** 4).sum()):.2f}; max |Delta l| = "
      f"{np.abs(dqc.reshape(-1, 3)[:, 2]).max():.2e} d")

# %% [markdown]
# ## Figs. 4.7 and 4.8 — rigidity, lambda_min and stress through the two plastic events
# Thesis: 0 <= gamma <= 0.002 (its sample's first two events). Here the window holding the two
# events of the quick sample (Delta gamma_Th = 1e-4). Rigidity at event steps is not plotted (the
# simulated difference quotient spans the jump).

# %%
gev = [e["scalars"][1] for e in coarse.events]
win = (R["gamma"] >= min(gev) - 2e-3) & (R["gamma"] <= max(gev) + 1.5e-3)
okw = win & ok
fig, axs = new_figure(1, 2, figsize=(9, 3.6))
axs[0].plot(R["gamma"][okw], R["g_sim"][okw], ".", ms=3, label="simulation")
axs[0].plot(R["gamma"][win & (R["event"] == 0)], R["g_th"][win & (R["event"] == 0)], "o", ms=3,
            mfc="none", label="theory (H)")
axs[0].set_xlabel("gamma"); axs[0].set_ylabel("g [k_N]"); axs[0].legend(fontsize=7)
axs[1].plot(R["gamma"][win], R["lambda_min"][win], ".", ms=3)
axs[1].set_xlabel("gamma"); axs[1].set_ylabel("lambda_min [k_N]")
save_figure(fig, "fig_4_7", dict(gamma=R["gamma"][win], g_sim=R["g_sim"][win], g_th=R["g_th"][win],
                                 lambda_min=R["lambda_min"][win], event=R["event"][win]), meta,
            caption="rigidity g and lambda_min through the two plastic events")
fig, ax = new_figure()
ax.plot(R["gamma"][win], R["sigma"][win], "o", ms=2, label="simulation")
ax.plot(R["gamma"][win], R["sigma_th"][win], "-", lw=0.8, label="theory (Eq. 4.51)")
ax.set_xlabel("gamma"); ax.set_ylabel("sigma [k_N]"); ax.legend(fontsize=7)
ins = ax.inset_axes([0.58, 0.1, 0.38, 0.38])
ze = np.abs(R["gamma"] - gev[0]) < 4e-4
ins.plot(R["gamma"][ze], R["sigma"][ze], "o", ms=2, label="simulation")
ins.plot(R["gamma"][ze], R["sigma_th"][ze], "-", lw=0.8, label="theory (Eq. 4.51)")
ins.set_xlabel("gamma", fontsize=6); ins.set_ylabel("sigma [k_N]", fontsize=6)
ins.tick_params(labelsize=5)
ins.xaxis.get_offset_text().set_fontsize(5); ins.yaxis.get_offset_text().set_fontsize(5)
save_figure(fig, "fig_4_8", dict(gamma=R["gamma"][win], sigma=R["sigma"][win],
                                 sigma_th=R["sigma_th"][win]), meta,
            caption="stress through the two plastic events; inset: around the first")
for e in coarse.events:
    print(f"event at gamma_c = {e['scalars'][1]:.4f}: stress drop {e['scalars'][2] - e['scalars'][3]:.2e} k_N, "
          f"g {e['scalars'][4]:.4f} -> {e['scalars'][5]:.4f}, lambda_min {e['scalars'][6]:.4f} -> "
          f"{e['scalars'][7]:.4f}, contacts created {len(e['created'])}, broken {len(e['broken'])}")
d = np.abs(R["g_sim"] - R["g_th"])[okw]
print(f"Fig. 4.7: max |g_sim - g_th| on smooth steps of the window {d.max():.2e} k_N (O(Delta gamma g') "
      f"forward-difference error plus |g_H - g_J|)")

# %% [markdown]
# ### Verdict for Figs. 4.4–4.8 (numbers printed above)
# * Fig. 4.4: the lowest mode changes across the event (overlap of the eigenvectors well below 1) and
#   lambda_min jumps (C22); rotations (colour) take part in the mode. At N = 128 the domain/quadrupole
#   structure the thesis describes for N = 1024 cannot be judged.
# * Fig. 4.5: the simulated relaxation rate equals the theory of the exact kernel Jacobian to ~1e-6
#   relative; the thesis's Hessian theory differs by ~1e-2 relative (invisible in a quiver plot, as the
#   thesis says, but not round-off: the projection's history term, App. I).
# * Fig. 4.6: the non-affine displacement at gamma_c is collective (participation printed), with rotations.
# * Figs. 4.7/4.8: theory and simulated g agree on smooth steps to the forward-difference error; g and
#   lambda_min jump at the first event (contacts broken); the second event of this sample is a tiny stress
#   drop without contact change and with continuous lambda_min. Window: around our sample's events, not
#   the thesis's 0 <= gamma <= 0.002.
