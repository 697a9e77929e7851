# %% [markdown]
# # Appendix I — does the harmonic Jacobian equal the Hessian? (claim C19)
#
# **Thesis claim.** For the harmonic contact model (Eqs. 4.8–4.10) the Jacobian J = -dF~/dq
# (App. I.1–I.3) equals the Hessian of Eq. (4.20) (App. H.1), because the tangential force is no
# longer history dependent (App. I.2 drops the terms that involve (n . f_T) / r).
#
# **Computation.** `thesis_repro.matrices.jacobian` is the exact derivative of the package's
# force kernel with its tangential-history rule (checked against finite differences of
# `evaluate_forces` in tests/test_hessian.py); `hessian` is Eq. (4.20). We measure max|J - H| (k_N)
# at gamma = 0 (the state right after friction is switched on, xi_T = 0) and at every accepted state
# of the cached Chapter 4 run (N = 128, seed 1, phi = 0.90, k_T/k_N = 1, projection on; relaxer FIRE
# + Newton to F_Th = 1e-14), split J - H into its blocks, and compare the difference with the
# history terms the derivation predicts:
# * with the projection: A_ij gains k_T [n (P xi)^T + (xi . n) P] / r (the projected spring turns
#   with the contact), magnitude k_T |xi_T| / r;
# * without the projection: the torque row gains -k_T (xi_T . n) u^T / r, which vanishes when
#   xi_T is perpendicular to n (Err = 0 of Eq. F.1).

# %%
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np
from thesis_repro import aqs, ch4_runs as runs, contacts as ct, fd, matrices as hs
from thesis_repro.figures import new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
spec = runs.quick_spec(SCALE)
model = runs.model_for("harmonic")
m0 = runs.model_for("harmonic_noproj")
run = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
run0 = runs.coarse_run("harmonic_noproj", spec.n, spec.seed, spec.err_gamma_max)
start = runs.start_packing("harmonic", spec.n, spec.seed)
R = run.records
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0, relaxer="fire+newton")


def decompose(p, m):
    """max|J - H| split into the translational (xy rows/cols), the torque row, and the l column
    parts, and the predicted size max_c k_T |xi_T| / r (projection) or k_T |xi_T . n| / r (no
    projection)."""
    D = (hs.jacobian(p, m) - hs.hessian(p, m)).toarray()
    n = p.n
    t = np.r_[[a for i in range(n) for a in (3 * i, 3 * i + 1)]]
    l = np.arange(2, 3 * n, 3)
    g = ct.contact_geometry(p)
    xi = g.xi
    xin = xi[:, 0] * g.n[:, 0] + xi[:, 1] * g.n[:, 1]
    if m.projection:
        pred = m.kt * np.hypot(xi[:, 0] - xin * g.n[:, 0], xi[:, 1] - xin * g.n[:, 1]) / g.r
    else:
        pred = m.kt * np.abs(xin) / g.r
    return dict(total=np.abs(D).max(), tt=np.abs(D[np.ix_(t, t)]).max(),
                lt=np.abs(D[np.ix_(l, t)]).max(), tl=np.abs(D[np.ix_(t, l)]).max(),
                ll=np.abs(D[np.ix_(l, l)]).max(), pred=pred.max() if pred.size else 0.0,
                sym_J=np.abs(hs.jacobian(p, m).toarray()
                             - hs.jacobian(p, m).toarray().T).max())


# %% [markdown]
# ## At gamma = 0 (xi_T = 0)

# %%
d0 = decompose(start, model)
Jfd = fd.jacobian_fd(start, model, 1e-5)
print(f"gamma = 0: max|J - H| = {d0['total']:.1e} k_N; max|J_fd - H| = "
      f"{np.abs(Jfd - hs.hessian(start, model).toarray()).max():.1e} k_N (FD step 1e-5); "
      f"recorded in the run: {R['jh_diff'][0]:.1e}")

# %% [markdown]
# ## Along the sheared path: Fig. I.1 (measured, not in the thesis)
# max|J - H| and |g_H - g_J| (rigidity by a sparse solve with H, Eq. 4.42–4.48, and with J) at every
# accepted state.

# %%
fig, axs = new_figure(1, 2)
axs[0].semilogy(R["gamma"], np.maximum(R["jh_diff"], 1e-17), ".", ms=2)
axs[0].set_xlabel("gamma"); axs[0].set_ylabel("max|J - H| [k_N]")
dg = np.abs(R["g_th"] - R["g_th_jac"])
axs[1].semilogy(R["gamma"], np.maximum(dg, 1e-17), ".", ms=2)
axs[1].set_xlabel("gamma"); axs[1].set_ylabel("|g_H - g_J| [k_N]")
save_figure(fig, "fig_I_1", dict(gamma=R["gamma"], jh_diff=R["jh_diff"], g_H=R["g_th"],
                                 g_J=R["g_th_jac"]), meta,
            caption="harmonic Jacobian vs Hessian and their rigidities along the AQS path")
print(f"along the path (gamma <= {R['gamma'][-1]:.3f}): max|J - H| = {np.nanmax(R['jh_diff']):.2e} k_N, "
      f"median {np.nanmedian(R['jh_diff'][1:]):.2e}; |g_H - g_J| max {np.nanmax(dg):.2e}, relative "
      f"{np.nanmax(dg / np.abs(R['g_th'])):.1e}")

# %% [markdown]
# ## Which term differs, and why

# %%
states = [("final, projection", run.packing, model), ("final, no projection", run0.packing, m0)]
for k, ev in enumerate(run.events):
    states.append((f"event {k} gamma_c-", aqs.unpack_state(ev, "minus_"), model))
for name, p, m in states:
    d = decompose(p, m)
    print(f"{name} (gamma = {p.gamma:.4f}): max|J - H| = {d['total']:.3e}: xy-xy blocks {d['tt']:.2e}, "
          f"l-row {d['lt']:.2e}, l-column {d['tl']:.2e}, l-l {d['ll']:.1e}; predicted history term "
          f"{d['pred']:.3e} k_N; max|J - J^T| = {d['sym_J']:.2e}")

# %% [markdown]
# ## Verdict (numbers printed above)
# **C19 holds at gamma = 0** (J = H to round-off, xi_T = 0) and **does not hold along the sheared
# path**: there J - H is the history term that App. I.2 drops. With the projection (the model of
# Chapter 4) it sits in the translational blocks only and has the predicted size: max|J - H| lies
# between the largest per-contact k_T |xi_T| / r and a few times it (the diagonal blocks sum over the
# contacts of a grain). The projected spring rotates with the contact, which changes the normal
# force; J is then non-symmetric by the same amount.
# Without the projection the difference sits in the torque row and is k_T |xi_T . n| / r, i.e. it
# would vanish only if Err of Eq. (F.1) were zero — which App. F shows it is not. The consequence for
# the rigidity is small but above round-off (|g_H - g_J| printed above); the exact-Jacobian theory is
# the one that matches the simulated stress to the Taylor remainder (validation C14).
