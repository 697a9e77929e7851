# %% [markdown]
# # Appendix I — does the harmonic Jacobian equal the Hessian? (claim C19)
#
# **Thesis claim.** For the harmonic contact model (Eqs. 4.8–4.10) the Jacobian J = -dF~/dq
# (App. I.1–I.3) equals the Hessian of Eq. (4.20) (App. H.1), because the tangential force is no
# longer history dependent (App. I.2 drops the terms that involve (n . f_T) / r).
#
# **Computation.** `thesis_repro.analysis.matrices.jacobian` is the exact derivative of the package's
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
import numpy as np

from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
A = aps.jacobian_hessian_study(SCALE)   # the runs are records of the store
spec, R = A["spec"], A["run"].records
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0,
            relaxer="fire+newton")

# %% [markdown]
# ## At gamma = 0 (xi_T = 0)
# Right after friction is switched on there is no tangential history, so the dropped terms
# vanish and J = H should hold to round-off; the finite-difference Jacobian of the kernel is the
# independent reference (its error at step 1e-5 is ~1e-9 k_N), and the run records the same
# difference at its first state.

# %%
d0 = A["start_check"]
print(f"gamma = 0: max|J - H| = {d0['total']:.1e} k_N; max|J_fd - H| = {d0['fd']:.1e} k_N "
      f"(FD step 1e-5); recorded in the run: {R['jh_diff'][0]:.1e}")

# %% [markdown]
# ## Along the sheared path: Fig. I.1 (measured, not in the thesis)
# max|J - H| and |g_H - g_J| (rigidity by a sparse solve with H, Eqs. 4.42–4.48, and with J)
# at every accepted state.  Once the contacts have rotated, xi_T is no longer zero and the
# history term appears.

# %%
fig, axs = new_figure(1, 2)
axs[0].semilogy(R["gamma"], np.maximum(R["jh_diff"], 1e-17), ".", ms=2)
axs[0].set(xlabel="gamma", ylabel="max|J - H| [k_N]")
dg = np.abs(R["g_th"] - R["g_th_jac"])
axs[1].semilogy(R["gamma"], np.maximum(dg, 1e-17), ".", ms=2)
axs[1].set(xlabel="gamma", ylabel="|g_H - g_J| [k_N]")
save_figure(fig, "fig_I_1", dict(gamma=R["gamma"], jh_diff=R["jh_diff"], g_H=R["g_th"],
                                 g_J=R["g_th_jac"]), meta,
            caption="harmonic Jacobian vs Hessian and their rigidities along the AQS path")
print(f"along the path (gamma <= {R['gamma'][-1]:.3f}): max|J - H| = "
      f"{np.nanmax(R['jh_diff']):.2e} k_N, median {np.nanmedian(R['jh_diff'][1:]):.2e}; "
      f"|g_H - g_J| max {np.nanmax(dg):.2e}, relative {np.nanmax(dg / np.abs(R['g_th'])):.1e}")

# %% [markdown]
# ## Which term differs, and why
# For both final states and the state before every event: the blocks where J - H sits, the
# history term the derivation predicts, and the asymmetry of J.

# %%
for name, p, m in A["states"]:
    d = aps.jacobian_minus_hessian(p, m)
    print(f"{name} (gamma = {p.gamma:.4f}): max|J - H| = {d['total']:.3e}: xy-xy blocks "
          f"{d['tt']:.2e}, l-row {d['lt']:.2e}, l-column {d['tl']:.2e}, l-l {d['ll']:.1e}; "
          f"predicted history term {d['pred']:.3e} k_N; max|J - J^T| = {d['sym_J']:.2e}")

# %% [markdown]
# ## Reading the numbers
# If C19 holds only at gamma = 0, J - H along the path is the history term that App. I.2 drops.
# With the projection (the model of Chapter 4) it should sit in the translational blocks only
# and have the predicted size: max|J - H| between the largest per-contact k_T |xi_T| / r and a
# few times it (the diagonal blocks sum over the contacts of a grain).  The projected spring
# rotates with the contact, which changes the normal force; J is then non-symmetric by the same
# amount.  Without the projection the difference sits in the torque row and is
# k_T |xi_T . n| / r: it would vanish only if Err of Eq. (F.1) were zero, which App. F measures.
# The consequence for the rigidity is |g_H - g_J| (printed above); the exact-Jacobian theory is
# the one that matches the simulated stress to the Taylor remainder (C14).  Stored verdicts:

# %%
print_claims("C19", "C14")
