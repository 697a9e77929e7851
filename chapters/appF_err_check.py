# %% [markdown]
# # Appendix F — is the normal component of the integrated tangential displacement zero? (Fig. F.1)
#
# **Thesis claim (C18).** Without the second (projection) term of Eq. (4.10), the integral
# xi_T = ∫ v_T dt over a contact's life stays perpendicular to n_ij along the AQS path of the
# harmonic model: Err of Eq. (F.1), the ratio |(xi_T . n) n| / |xi_T|, maximised over contacts, is
# < 3e-16 at every strain (Fig. F.1), so dropping the projection is harmless.
#
# **Computation.** Two cached AQS runs of `thesis_repro.ch4_runs` (N = 128, seed 1, phi = 0.90,
# k_T/k_N = 1, Delta gamma_in = Delta gamma_Th = 1e-4, relaxer FIRE to 1e-9 then Newton with the exact
# kernel Jacobian, to F_Th = 1e-14): the model *without* the projection (`harmonic_noproj`: the kernel
# advances xi_T by the tangential relative displacement of each step, Eq. 4.10's first term, and never
# removes its normal part) and the Chapter 4 model *with* it. Err is evaluated on the stored xi_T of
# every touching contact at every accepted state (`thesis_repro.contacts.err_f1`).

# %%
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np
from thesis_repro import ch4_runs as runs
from thesis_repro.contacts import contact_geometry as pair_geometry, err_f1
from thesis_repro.figures import new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
spec = runs.quick_spec(SCALE)
noproj = runs.coarse_run("harmonic_noproj", spec.n, spec.seed, spec.err_gamma_max)
proj = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0,
            relaxer="fire+newton", dgamma=1e-4)

# %% [markdown]
# ## Fig. F.1 — max Err against gamma, with and without the projection

# %%
R0, R1 = noproj.records, proj.records
fig, ax = new_figure()
ax.semilogy(R0["gamma"], np.maximum(R0["err"], 1e-18), "o", ms=2, label="Eq. (4.10) without projection")
ax.semilogy(R1["gamma"], np.maximum(R1["err"], 1e-18), ".", ms=2, label="with projection")
ax.axhline(3e-16, color="k", lw=0.6, ls="--", label="thesis bound 3e-16")
ax.set_xlabel("gamma"); ax.set_ylabel("max Err (Eq. F.1)"); ax.legend(fontsize=7)
save_figure(fig, "fig_F_1", dict(gamma_noproj=R0["gamma"], err_noproj=R0["err"],
                                 gamma_proj=R1["gamma"], err_proj=R1["err"]), meta,
            caption="Err of Eq. (F.1) along the AQS path, with and without the projection")
for name, R in (("without projection", R0), ("with projection", R1)):
    e = R["err"]
    print(f"{name}: gamma <= {R['gamma'][-1]:.3f}, max Err = {np.nanmax(e):.3e}; Err at gamma = 0: "
          f"{e[0]:.1e}; first strain with Err > 3e-16: "
          f"{R['gamma'][np.argmax(e > 3e-16)] if np.any(e > 3e-16) else 'none'}")

# %% [markdown]
# ## Why Err grows without the projection
# Each relaxation/strain increment adds to xi_T the tangential part of the relative displacement with
# respect to the *current* normal. Once a contact has rotated by an angle theta since xi_T was
# accumulated, the old tangential increments have a normal component ~ sin(theta) |xi_T|. Per contact,
# at the end of the unprojected run, we compare Err with |sin| of the rotation of n since gamma = 0 for
# contacts that existed throughout (an estimate: xi_T is also accumulated after gamma = 0).

# %%
p_end = noproj.packing
p0 = runs.start_packing("harmonic_noproj", spec.n, spec.seed)
m0 = runs.model_for("harmonic_noproj")
ge, g0 = pair_geometry(p_end, m0), pair_geometry(p0, m0)
ke, k0 = ge.i * p_end.n + ge.j, g0.i * p0.n + g0.j
common, ie, i0 = np.intersect1d(ke, k0, return_indices=True)
xi = ge.xi[ie]
nrm = np.hypot(xi[:, 0], xi[:, 1])
ok = nrm > 0
err_c = np.abs(xi[ok, 0] * ge.n[:, 0][ie][ok] + xi[ok, 1] * ge.n[:, 1][ie][ok]) / nrm[ok]
rot = np.abs(ge.n[:, 0][ie][ok] * g0.n[:, 1][i0][ok] - ge.n[:, 1][ie][ok] * g0.n[:, 0][i0][ok])
fig, ax = new_figure()
ax.loglog(rot, err_c, "o", ms=3, label="contacts, Eq. (4.10) without projection")
lim = np.array([max(rot.min(), 1e-8), rot.max()])
ax.loglog(lim, lim, "k--", lw=0.6, label="Err = |sin(rotation)|")
ax.set_xlabel("|sin| of the rotation of n since gamma = 0"); ax.set_ylabel("Err per contact")
ax.legend(fontsize=7)
save_figure(fig, "fig_F_1_rotation", dict(sin_rotation=rot, err=err_c), meta,
            caption="Err per contact against the rotation of its normal since gamma = 0")
print(f"{ok.sum()} contacts present at gamma = 0 and {p_end.gamma:.3f}: median Err {np.median(err_c):.2e}, "
      f"median |sin rotation| {np.median(rot):.2e}; correlation of logs "
      f"{np.corrcoef(np.log(err_c + 1e-30), np.log(rot + 1e-30))[0, 1]:.2f}")
print(f"with projection, final state: max Err = {err_f1(proj.packing, runs.model_for('harmonic')):.2e}")

# %% [markdown]
# ## Verdict (numbers printed above)
# **C18 does not reproduce for Eq. (4.10) without the projection:** in this kernel max Err grows with
# strain far above 3e-16 (it follows the rotation of the contacts, as the second figure shows), so the
# second term of Eq. (4.10) is *not* numerically zero along an AQS path. With the projection applied,
# Err is round-off (a few 1e-16), which is what the thesis's Fig. F.1 shows; we read the thesis's
# figure as having been computed with the projected history (or with a history rotated with the
# contact), not with the plain integral its text describes. Chapter 4 therefore uses the projection.
