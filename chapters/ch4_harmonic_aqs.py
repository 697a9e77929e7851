# %% [markdown]
# # Chapter 4 — harmonic frictional grains under athermal quasistatic shear
#
# Chapter 4 of the thesis leaves the linear regime.  It shears a packing step by step to finite
# strain (athermal quasistatic shear, AQS) and asks whether the eigenvalue analysis still
# describes the stress and the rigidity between plastic events, and whether the lowest
# eigenvalue announces the events.  To make the analysis exact it changes the contact model:
# the normal force is Hookean, k_N xi_N n (Eq. 4.8), and the tangential force a linear spring
# -k_T xi_T (Eq. 4.9) whose stretch is projected onto the current tangent (Eq. 4.10).  The
# tangential force is then no longer history dependent, the forces derive from an energy and
# the Jacobian becomes the symmetric Hessian of Eq. (4.20).  Parameters: k_T/k_N = 1,
# phi = 0.90, drag eta_D = 1, no slip.
#
# AQS (Sec. 4.2): step strain Delta gamma_in = 1e-4, relaxation to F_Th = 1e-14 k_N d at every
# step, plastic events found by the criterion of Sec. 4.4 and bracketed by decimal
# backtracking down to Delta gamma_Th.  Theory: g = g_A + g_NA (Eqs. 4.42–4.48) by a sparse
# solve with the Hessian of Eq. (4.20) and with the exact kernel Jacobian; sigma_th of
# Eq. (4.51); lambda_min of the Hessian.
#
# Where we differ: the thesis draws Figs. 4.4–4.6 at N = 1024 and averages Fig. 4.9 over 30
# samples; the quick scale uses one N = 128 sample for all of them, the paper scale the thesis's
# sizes (`thesis_repro.studies.scales`).  The relaxer is not the thesis's damped dynamics (next
# cell).

# %%
import numpy as np

from thesis_repro.studies import ch4_aqs as runs
from thesis_repro.app.figures import (
    fold_lees_edwards, new_figure, quiver_field, rotation_vlim, save_figure, scale_from_env)
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
spec, coarse, fine, fine_events = runs.chapter_runs(SCALE)   # records of the store
R = coarse.records
ok = runs.smooth_steps(R)
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0,
            relaxer="fire+newton")
print(f"relaxer of all states: {coarse.config.relaxer}; plastic criterion: "
      f"{coarse.config.plastic_criterion}")

# %% [markdown]
# **Relaxer and criterion of every figure.** Every force-balanced state of this chapter comes
# from FIRE to |F~| < 1e-9 followed by a Newton polish with the exact sparse kernel Jacobian to
# F_Th = 1e-14 (`relax_to_fb(method="fire+newton")`), not from the thesis's damped dynamics,
# which stalls above F_Th (see the relaxer benchmark).  A uniform translation of all grains
# changes neither r_ij nor xi_T, so it is an exact zero mode (C21) and states are compared
# modulo it: FIRE's velocity mixing v <- (1 - a) v + a |v| F^ does not conserve momentum with
# two masses, so FIRE states differ from the damped-dynamics state by a rigid translation
# (3.4e-7 d after a 1e-4 strain step) and by 2.6e-11 d after removing it (target 1e-10 d).
# These two numbers are not computed here: N = 128, seed 1, measured by
# `tests/benchmarks/test_aqs_speed.py::test_bench_aqs_step` (see its docstring).  Plastic
# steps use the thesis's criterion (`AQSConfig` default `plastic_criterion="thesis"`).
#
# ## Fig. 4.1 — stress–strain curve, simulation and theory (Delta gamma_Th = Delta gamma_in)
#
# The thesis's first test of the analysis: sigma_th of Eq. (4.51), computed from the Hessian
# at each state, against the simulated shear stress along the whole AQS path.  They agree
# except at the stress drops, where the state jumps (claim C14).

# %%
fig, ax = new_figure()
ax.plot(R["gamma"], R["sigma"], "o", ms=2, label="simulation")
ax.plot(R["gamma"], R["sigma_th"], "-", lw=0.8, label="theory (Eq. 4.51, Hessian)")
ax.set(xlabel="gamma", ylabel="sigma [k_N]")
ax.legend()
save_figure(fig, "fig_4_1", dict(gamma=R["gamma"], sigma=R["sigma"], sigma_th=R["sigma_th"]),
            meta, caption="stress-strain curve, simulation and theory, Delta gamma_Th = 1e-4")
A = runs.stress_agreement(R)
print(f"smooth steps: {A['smooth']} of {A['steps']}; max|sigma_th - sigma| there "
      f"{A['max_smooth']:.2e}; at events {A['min_event']:.2e} .. {A['max_event']:.2e}")

# %% [markdown]
# ## Fig. 4.2 — dependence on the refinement threshold Delta gamma_Th (1e-4 against 1e-8)
#
# The event strain gamma_c is bracketed by backtracking; the thesis shows that refining the
# bracket from 1e-4 to 1e-8 leaves the stress–strain curve unchanged (claim C15).

#
# Where the thesis's criterion stalls (a smooth branch of slightly negative rigidity, on which
# condition (i) flags every step, so every step is refined to 1e-8), the branch stops at the
# stall cap and the opt-in "rearrangement" criterion's branch (not the thesis's protocol:
# a stress decrease is plastic only with a contact change) is drawn beside it, labelled.
# The cap (`AQSConfig.stall_trials`) counts trial steps in which the accepted strain has not
# advanced by Delta gamma_in: a resolved event costs a few tens of them, the stalled branch
# five per 1e-8 of strain, so a cap of a few thousand separates the two without touching the
# criterion itself.  At the quick scale the branch ends at gamma = 0.046, before any such
# branch, and both curves are the thesis's.

# %%
FB = runs.fine_branch_summaries(SCALE)   # the branches' paths (without their event states)
fig, ax = new_figure()
ax.plot(R["gamma"], R["sigma"], "o", ms=2, label="Delta gamma_Th = 1e-4")
cols = dict(gamma=fine["gamma"], sigma=fine["sigma"])
if "rearrangement" in FB:
    rr, st = FB["rearrangement"], FB["thesis"]
    ax.plot(rr["gamma"], rr["sigma"], "x", ms=2, color="tab:green",
            label="Delta gamma_Th = 1e-8, opt-in 'rearrangement' criterion")
    ax.axvline(float(st["stalled_at"]), color="gray", lw=0.5, ls="--")
    cols.update(gamma_rearrangement=rr["gamma"], sigma_rearrangement=rr["sigma"])
    print(f"thesis criterion, Delta gamma_Th = 1e-8: stalled at gamma = "
          f"{float(st['stalled_at']):.6f} (no advance of Delta gamma_in since gamma = "
          f"{float(st['stall_from']):.6f} in {spec.fine_stall_trials} trials); the "
          f"'rearrangement' branch reaches gamma = {rr['gamma'][-1]:.4f} with "
          f"{len(rr['event_scalars'])} events")
# drawn last: where the two 1e-8 branches coincide the thesis's one stays visible
ax.plot(fine["gamma"], fine["sigma"], "^", ms=1.5, color="tab:orange",
        label="Delta gamma_Th = 1e-8")
ax.set(xlabel="gamma", ylabel="sigma [k_N]")
ax.legend(fontsize=6)
save_figure(fig, "fig_4_2", cols, meta,
            caption="stress-strain curve for Delta gamma_Th = 1e-4 and 1e-8"
                    + (" (dashed: where the thesis's criterion stalls)" if "rearrangement" in FB
                       else ""))

# %%
print_claims("C14", "C15")

# %% [markdown]
# ## Figs. 4.3 / 4.7 — lambda_min and g near the events (Delta gamma_Th = 1e-8)
#
# Sec. 4.4 calls a step plastic if (i) the stress decreases, sigma(gamma) - sigma(gamma -
# Delta gamma) < 0, or (ii) the rigidity drops by more than 1e-2 k_N.  Such a step is undone
# and retried with a ten times smaller strain step (backtracking) until the step is
# Delta gamma_Th; gamma_c- and gamma_c+ = gamma_c- + Delta gamma_Th bracket the event, and the
# states at both ends are stored with the event (`runs.Event` names its scalars: strain,
# stress, g_th and lambda_min at gamma_c- and gamma_c+).
#
# The naive expectation is that the lowest eigenvalue lambda_min goes to zero as a plastic
# event approaches (a saddle-node bifurcation, as for frictionless grains).  The thesis finds
# none: lambda_min and g stay flat up to gamma_c and jump there, because the event is the
# release of contacts, not the softening of a mode (claims C16, C22).  The first events
# resolved to 1e-8 (at most four: the paper scale's branch has over a thousand) are drawn
# against gamma - gamma_c; the verdicts of C16 and C22 read every event.  The simulated g is
# a forward difference of the stress, so it spikes at the step that crosses gamma_c: only the
# theory's g is a property of one state there.

# %%
SHOW_EVENTS = fine_events[:4]
print(f"{len(fine_events)} events on the 1e-8 branch; the first {len(SHOW_EVENTS)} drawn")
fig, axs = new_figure(1, 2)
for k, e in enumerate(SHOW_EVENTS, 1):
    gc = e.gamma_plus
    sel = np.abs(fine["gamma"] - gc) < 3e-4
    axs[0].plot(fine["gamma"][sel] - gc, fine["lambda_min"][sel], "o", ms=3,
                label=f"{k}: gamma_c = {gc:.6f}")
    col = axs[0].lines[-1].get_color()
    axs[1].plot(fine["gamma"][sel] - gc, fine["g_th"][sel], "o", ms=3, mfc="none", color=col,
                label=f"theory {k}")
    axs[1].plot(fine["gamma"][sel] - gc, fine["g_sim"][sel], ".", ms=3, color=col,
                label=f"sim. {k}")
    z = [int(fine["contacts"][np.argmin(np.abs(fine["gamma"] - g))])
         for g in (e.gamma_minus, e.gamma_plus)]
    print(f"gamma_c = {gc:.10f}: lambda_min {e.lambda_minus:.6e} -> {e.lambda_plus:.6e}, "
          f"g {e.g_minus:.5f} -> {e.g_plus:.5f}, contacts {z[0]} -> {z[1]}")
axs[0].set(xlabel="gamma - gamma_c", ylabel="lambda_min [k_N]")
axs[1].set(xlabel="gamma - gamma_c", ylabel="g [k_N]")
axs[0].legend(fontsize=6)
axs[1].legend(fontsize=5, ncol=2, loc="upper right")
save_figure(fig, "fig_4_3", dict(gamma=fine["gamma"], lambda_min=fine["lambda_min"],
                                 g_th=fine["g_th"], g_sim=fine["g_sim"]), meta,
            caption="lambda_min and g near the first resolved events, Delta gamma_Th = 1e-8")

# %%
print_claims("C16", "C22")

# %% [markdown]
# ## Fig. 4.9 — rigidity along the path, averaged over the samples
#
# The rigidity g of Eq. (4.49) from the Hessian against the simulated difference quotient of
# the stress, averaged over the samples (the thesis: 30, with error bars; the quick scale: one)
# on the strain grid of Delta gamma_in: a sample counts at a strain only where its step has no
# event.  The dashed line is the first sample's theory with the exact kernel Jacobian: the two
# theories differ by the history term of the projection that App. I drops (the printed
# max |g_H - g_J|).  The simulated g is the forward difference [sigma(gamma + Delta gamma) -
# sigma(gamma)] / Delta gamma of the next accepted step, so it carries an
# O(Delta gamma dg/dgamma) error and is meaningless across an event.

# %%
P = runs.path_summaries("harmonic", spec.n, spec.seeds, spec.gamma_max, dgamma_in=spec.dgamma_in)
A = runs.sample_average(P, spec.gamma_max, spec.dgamma_in)
fig, ax = new_figure()
ax.errorbar(A["gamma"], A["g_sim_mean"], yerr=A["g_sim_sd"], fmt=".", ms=2, lw=0.3,
            label=f"simulation, mean +- sd of {len(P)} sample(s)")
ax.plot(A["gamma"], A["g_th_mean"], "-", lw=0.8, label="theory, Hessian (mean)")
ax.plot(R["gamma"], R["g_th_jac"], "--", lw=0.6,
        label=f"theory, kernel Jacobian (seed {spec.seed})")
ax.set(xlabel="gamma", ylabel="g [k_N]")
ax.legend(fontsize=7)
save_figure(fig, "fig_4_9", dict(A, gamma_seed=R["gamma"], g_th_jac_seed=R["g_th_jac"]),
            dict(meta, samples=len(P), seeds=list(P)),
            caption="rigidity g along the AQS path: simulation vs theory, averaged over samples")
print(f"{len(P)} samples; at a strain {A['count'].min()}..{A['count'].max()} of them have a "
      f"simulated g; mean sd over samples {np.nanmean(A['g_sim_sd']):.3f} k_N")
print(f"max |g_H - g_J| = {np.nanmax(np.abs(R['g_th'] - R['g_th_jac'])):.2e} k_N "
      "(the projection's history term dropped by App. I)")

# %% [markdown]
# ## Figs. 4.4–4.6 — modes and displacements at the first resolved event (Delta gamma_Th = 1e-8)
#
# The thesis draws these at N = 1024.  Where the scale's maps N differs from the sample's
# (`maps_n`; paper: 1024), a packing of that size is sheared with Delta gamma_Th = 1e-4 until its
# first plastic event, and a branch with Delta gamma_Th = 1e-8 resolves that event
# (`runs.maps_event`); otherwise the figures take the sample's own 1e-8 branch.
#
# Fig. 4.4: the eigenvector of lambda_min at gamma_c- and gamma_c+ (arrows: x, y components;
# colour: rotational component l).  The thesis reads a change of the mode's structure across
# the event.  Fig. 4.5: the non-affine relaxation rate |dq/dgamma> at gamma_c+ from the theory
# (sparse solve with the Hessian, Eq. 4.37) and from the simulation, [q(gamma_c+ + 1e-8) -
# q(gamma_c+)] / 1e-8 minus the affine part (y, 0, 0) and the rigid translation.  Fig. 4.6:
# the non-affine displacement across the event, q(gamma_c+) - q(gamma_c-) minus the affine
# step.  Positions are drawn in the Lees–Edwards frame folded into the box.

# %%
mspec, map_events = runs.maps_event(SCALE)   # N = maps_n (the thesis: 1024)
E = runs.first_event_fields(mspec, map_events)
meta_maps = dict(meta, N=mspec.maps_n)
pm, pp = E["minus"], E["plus"]
xm, ym = fold_lees_edwards(pm.q, pm.L, pm.gamma)
xp, yp = fold_lees_edwards(pp.q, pp.L, pp.gamma)
vl = rotation_vlim(E["v_minus"], E["v_plus"])
fig, axs = new_figure(1, 2, figsize=(9, 4))
quiver_field(axs[0], xm, ym, E["v_minus"], vlim=vl, scale=3 * pm.L / 10, width=0.004,
             title=f"gamma_c-: lambda_min = {E['lambda_minus']:.4f} [k_N]")
sc = quiver_field(axs[1], xp, yp, E["v_plus"], vlim=vl, scale=3 * pp.L / 10, width=0.004,
                  title=f"gamma_c+: lambda_min = {E['lambda_plus']:.4f} [k_N]")
fig.colorbar(sc, ax=list(axs), shrink=0.8, label="rotational component l of the eigenvector")
save_figure(fig, "fig_4_4", dict(minus_vec=E["v_minus"], plus_vec=E["v_plus"]),
            dict(meta_maps, gamma_minus=pm.gamma, gamma_plus=pp.gamma),
            caption=f"eigenvector of lambda_min at gamma_c- = {pm.gamma:.8f} and gamma_c+ = "
                    f"{pp.gamma:.8f}")
print(f"Fig. 4.4: overlap |<v(gamma_c-)|v(gamma_c+)>| = {abs(E['v_minus'] @ E['v_plus']):.3f} "
      f"(1 = same mode); lambda_min {E['lambda_minus']:.5f} -> {E['lambda_plus']:.5f}")

# %%
u_th, u_sim, u_j = E["u_hessian"], E["u_sim"], E["u_jacobian"]
arrow = 10 * pp.L / 100 / max(np.abs(u_th).max(), 1e-30) * 0.5
vl = rotation_vlim(u_th, u_sim)
fig, axs = new_figure(1, 2, figsize=(9, 4))
quiver_field(axs[0], xp, yp, u_th, vlim=vl, scale=arrow, width=0.004, title="theory |dq/dgamma>")
sc = quiver_field(axs[1], xp, yp, u_sim, vlim=vl, scale=arrow, width=0.004, title="simulation")
fig.colorbar(sc, ax=list(axs), shrink=0.8, label="rotational component dl/dgamma [d]")
save_figure(fig, "fig_4_5", dict(theory=u_th, simulation=u_sim), dict(meta_maps, gamma=pp.gamma),
            caption=f"non-affine relaxation rate at gamma_c+ = {pp.gamma:.8f}: theory vs "
                    "simulation")
rel = np.linalg.norm(u_sim - u_th) / np.linalg.norm(u_th)
rel_j = np.linalg.norm(u_sim - u_j) / np.linalg.norm(u_j)
print(f"Fig. 4.5: |u_sim - u_th| / |u_th| = {rel:.2e} with the Hessian theory, {rel_j:.2e} with "
      "the exact kernel Jacobian (they differ by the projection's history term, App. I)")

# %%
dqc = E["dq"]
fig, ax = new_figure()
sc = quiver_field(ax, xp, yp, dqc, vlim=rotation_vlim(dqc), width=0.004,
                  scale=0.5 * pp.L / 10 / max(np.abs(dqc).max(), 1e-30),
                  title="non-affine displacement at gamma_c")
fig.colorbar(sc, ax=ax, shrink=0.8, label="rotational component Delta l [d]")
save_figure(fig, "fig_4_6", dict(dq=dqc), dict(meta_maps, gamma_minus=pm.gamma,
                                               gamma_plus=pp.gamma),
            caption="non-affine displacement across the first resolved plastic event")
nrm = np.linalg.norm(dqc.reshape(-1, 3)[:, :2], axis=1)
print(f"Fig. 4.6: max |Delta q_c| = {nrm.max():.2e} d, participation "
      f"{(nrm ** 2).sum() ** 2 / (pp.n * (nrm ** 4).sum()):.2f}; max |Delta l| = "
      f"{np.abs(dqc.reshape(-1, 3)[:, 2]).max():.2e} d")

# %% [markdown]
# ## Figs. 4.7 and 4.8 — rigidity, lambda_min and stress through the two plastic events
#
# The thesis shows 0 <= gamma <= 0.002 (its sample's first two events): g follows the
# simulation between the events and jumps at them, lambda_min too, and the stress of Eq. (4.51)
# follows the simulated stress through both drops.  Here the window holding the first two events
# of the sample (Delta gamma_Th = 1e-4).  The rigidity at event steps is not plotted (the
# simulated difference quotient spans the jump).

# %%
win = runs.event_window(R, coarse, n_events=2)
okw = win & ok
fig, axs = new_figure(1, 2, figsize=(9, 3.6))
axs[0].plot(R["gamma"][okw], R["g_sim"][okw], ".", ms=3, label="simulation")
smooth = win & (R["event"] == 0)
axs[0].plot(R["gamma"][smooth], R["g_th"][smooth], "o", ms=3, mfc="none", label="theory (H)")
axs[0].set(xlabel="gamma", ylabel="g [k_N]")
axs[0].legend(fontsize=7)
axs[1].plot(R["gamma"][win], R["lambda_min"][win], ".", ms=3)
axs[1].set(xlabel="gamma", ylabel="lambda_min [k_N]")
save_figure(fig, "fig_4_7", dict(gamma=R["gamma"][win], g_sim=R["g_sim"][win], g_th=R["g_th"][win],
                                 lambda_min=R["lambda_min"][win], event=R["event"][win]), meta,
            caption="rigidity g and lambda_min through the two plastic events")

# %%
fig, ax = new_figure()
ax.plot(R["gamma"][win], R["sigma"][win], "o", ms=2, label="simulation")
ax.plot(R["gamma"][win], R["sigma_th"][win], "-", lw=0.8, label="theory (Eq. 4.51)")
ax.set(xlabel="gamma", ylabel="sigma [k_N]")
ax.legend(fontsize=7)
ins = ax.inset_axes([0.58, 0.1, 0.38, 0.38])
ze = np.abs(R["gamma"] - runs.Event.of(coarse.events[0]).gamma_plus) < 4e-4
ins.plot(R["gamma"][ze], R["sigma"][ze], "o", ms=2, label="simulation")
ins.plot(R["gamma"][ze], R["sigma_th"][ze], "-", lw=0.8, label="theory (Eq. 4.51)")
ins.set_xlabel("gamma", fontsize=6)
ins.set_ylabel("sigma [k_N]", fontsize=6)
ins.tick_params(labelsize=5)
ins.xaxis.get_offset_text().set_fontsize(5)
ins.yaxis.get_offset_text().set_fontsize(5)
save_figure(fig, "fig_4_8", dict(gamma=R["gamma"][win], sigma=R["sigma"][win],
                                 sigma_th=R["sigma_th"][win]), meta,
            caption="stress through the two plastic events; inset: around the first")
for ev in coarse.events[:2]:
    e = runs.Event.of(ev)
    print(f"event at gamma_c = {e.gamma_plus:.4f}: stress drop {e.drop:.2e} k_N, "
          f"g {e.g_minus:.4f} -> {e.g_plus:.4f}, lambda_min {e.lambda_minus:.4f} -> "
          f"{e.lambda_plus:.4f}, contacts created {len(ev['created'])}, broken {len(ev['broken'])}")
print(f"Fig. 4.7: max |g_sim - g_th| on smooth steps of the window "
      f"{np.abs(R['g_sim'] - R['g_th'])[okw].max():.2e} k_N (O(Delta gamma g') forward-difference "
      "error plus |g_H - g_J|)")

# %% [markdown]
# ## Where this chapter stands
#
# The stored verdicts of the claims the figures test are printed above (C14, C15, C16, C22);
# they come from `validation/test_ch4_aqs.py` on the same stored runs.  What the figures show
# beyond them, read off the printed numbers of this run:
#
# * Fig. 4.4: whether the lowest mode changes across the event is the printed overlap of the
#   two eigenvectors (1 = same mode), and lambda_min's jump is printed beside it.  At the quick
#   scale (N = 128) the domain and quadrupole structure the thesis describes for N = 1024 cannot
#   be judged; the paper scale draws N = 1024.
# * Fig. 4.5: the printed relative differences compare the simulated relaxation rate with the
#   theory of the Hessian and of the exact kernel Jacobian; the Hessian theory drops the
#   projection's history term (App. I), which is invisible in a quiver plot, as the thesis says,
#   but not round-off.
# * Fig. 4.6: the printed participation says how collective the displacement at gamma_c is.
# * Figs. 4.7/4.8: theory and simulated g agree on smooth steps to the forward-difference
#   error; the printed event lines say which events break contacts and how lambda_min jumps.
#   Window: around our sample's first two events, not the thesis's 0 <= gamma <= 0.002.
