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
# ## Fig. 4.1 — stress–strain curve, simulation and theory (Delta gamma_Th = Delta gamma_in)
# Claim C14: sigma_th agrees with sigma except at plastic events.

# %%
fig, ax = new_figure()
ax.plot(R["gamma"], R["sigma"], "o", ms=2, label="simulation")
ax.plot(R["gamma"], R["sigma_th"], "-", lw=0.8, label="theory (Eq. 4.51, Hessian)")
ax.set_xlabel("gamma"); ax.set_ylabel("sigma [k_N]"); ax.legend()
save_figure(fig, "fig_4_1", dict(gamma=R["gamma"], sigma=R["sigma"], sigma_th=R["sigma_th"]),
            meta)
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
save_figure(fig, "fig_4_2", dict(gamma=fine["gamma"], sigma=fine["sigma"]), meta)

# %% [markdown]
# ## Figs. 4.3 / 4.7 — lambda_min and g near the events (Delta gamma_Th = 1e-8)
# Claim C16: no precursor; lambda_min and g jump at gamma_c.

# %%
fig, axs = new_figure(1, 2)
for ev in fine_events:
    gc = ev["scalars"][1]
    sel = np.abs(fine["gamma"] - gc) < 3e-4
    axs[0].plot(fine["gamma"][sel] - gc, fine["lambda_min"][sel], "o", ms=3)
    axs[1].plot(fine["gamma"][sel] - gc, fine["g_th"][sel], "o", ms=3, mfc="none")
    axs[1].plot(fine["gamma"][sel] - gc, fine["g_sim"][sel], ".", ms=3)
    print(f"gamma_c = {gc:.10f}: lambda_min {ev['scalars'][6]:.6e} -> {ev['scalars'][7]:.6e}, "
          f"g {ev['scalars'][4]:.5f} -> {ev['scalars'][5]:.5f}, contacts created "
          f"{len(ev['created'])}, broken {len(ev['broken'])}")
axs[0].set_xlabel("gamma - gamma_c"); axs[0].set_ylabel("lambda_min [k_N]")
axs[1].set_xlabel("gamma - gamma_c"); axs[1].set_ylabel("g [k_N]")
save_figure(fig, "fig_4_3", dict(gamma=fine["gamma"], lambda_min=fine["lambda_min"],
                                 g_th=fine["g_th"], g_sim=fine["g_sim"]), meta)

# %% [markdown]
# ## Fig. 4.9-like — rigidity along the path (one sample at quick scale)

# %%
fig, ax = new_figure()
ax.plot(R["gamma"][ok], R["g_sim"][ok], ".", ms=2, label="simulation (forward difference)")
ax.plot(R["gamma"], R["g_th"], "-", lw=0.8, label="theory, Hessian")
ax.plot(R["gamma"], R["g_th_jac"], "--", lw=0.8, label="theory, kernel Jacobian")
ax.set_xlabel("gamma"); ax.set_ylabel("g [k_N]"); ax.legend()
save_figure(fig, "fig_4_9", dict(gamma=R["gamma"], g_sim=R["g_sim"], g_th=R["g_th"],
                                 g_th_jac=R["g_th_jac"]), meta)
print(f"max |g_H - g_J| = {np.nanmax(np.abs(R['g_th'] - R['g_th_jac'])):.2e} k_N "
      "(the projection's history term dropped by App. I)")
