# %% [markdown]
# # Appendix F — is the normal component of the integrated tangential displacement zero? (Fig. F.1)
#
# **Thesis claim (C18).** Without the second (projection) term of Eq. (4.10), the integral
# xi_T = ∫ v_T dt over a contact's life stays perpendicular to n_ij along the AQS path of the
# harmonic model: Err of Eq. (F.1), the ratio |(xi_T . n) n| / |xi_T|, maximised over contacts, is
# < 3e-16 at every strain (Fig. F.1), so dropping the projection is harmless.
#
# **Computation.** Two cached AQS runs of `thesis_repro.studies.ch4_aqs` (N = 128, seed 1, phi = 0.90,
# k_T/k_N = 1, Delta gamma_in = Delta gamma_Th = 1e-4, relaxer FIRE to 1e-9 then Newton with the exact
# kernel Jacobian, to F_Th = 1e-14): the model *without* the projection (`harmonic_noproj`: the kernel
# advances xi_T by the tangential relative displacement of each step, Eq. 4.10's first term, and never
# removes its normal part) and the Chapter 4 model *with* it. Err is evaluated on the stored xi_T of
# every touching contact at every accepted state (`thesis_repro.analysis.contacts.err_f1`).

# %%
import numpy as np

from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
spec, noproj, proj = aps.err_runs(SCALE)   # records of the store
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0,
            relaxer="fire+newton", dgamma=1e-4)

# %% [markdown]
# ## Fig. F.1 — max Err against gamma, with and without the projection
#
# The thesis's Fig. F.1 plots max Err along the path and finds it below 3e-16 throughout.  We
# draw both runs: if the plain integral stayed tangential, the two curves would coincide at
# round-off (values below 1e-18 are drawn at 1e-18 on the log axis).

# %%
R0, R1 = noproj.records, proj.records
fig, ax = new_figure()
ax.semilogy(R0["gamma"], np.maximum(R0["err"], 1e-18), "o", ms=2,
            label="Eq. (4.10) without projection")
ax.semilogy(R1["gamma"], np.maximum(R1["err"], 1e-18), ".", ms=2, label="with projection")
ax.axhline(3e-16, color="k", lw=0.6, ls="--", label="thesis bound 3e-16")
ax.set(xlabel="gamma", ylabel="max Err (Eq. F.1)")
ax.legend(fontsize=7)
save_figure(fig, "fig_F_1", dict(gamma_noproj=R0["gamma"], err_noproj=R0["err"],
                                 gamma_proj=R1["gamma"], err_proj=R1["err"]), meta,
            caption="Err of Eq. (F.1) along the AQS path, with and without the projection")
for name, R in (("without projection", R0), ("with projection", R1)):
    e = aps.err_summary(R)
    print(f"{name}: gamma <= {e['gamma_end']:.3f}, max Err = {e['max']:.3e}; Err at gamma = 0: "
          f"{e['first']:.1e}; first strain with Err > 3e-16: "
          f"{e['exceeds'] if e['exceeds'] is not None else 'none'}")

# %% [markdown]
# ## Why Err grows without the projection
# Each relaxation/strain increment adds to xi_T the tangential part of the relative
# displacement with respect to the *current* normal.  Once a contact has rotated by an angle
# theta since xi_T was accumulated, the old tangential increments have a normal component
# ~ sin(theta) |xi_T|.  Per contact, at the end of the unprojected run, we compare Err with
# |sin| of the rotation of n since gamma = 0 for contacts that existed throughout (an estimate:
# xi_T is also accumulated after gamma = 0).  Points on the diagonal mean that the rotation
# explains Err.

# %%
C = aps.err_against_rotation(spec, noproj)
fig, ax = new_figure()
ax.loglog(C["rot"], C["err"], "o", ms=3, label="contacts, Eq. (4.10) without projection")
lim = [max(C["rot"].min(), 1e-8), C["rot"].max()]
ax.loglog(lim, lim, "k--", lw=0.6, label="Err = |sin(rotation)|")
ax.set(xlabel="|sin| of the rotation of n since gamma = 0", ylabel="Err per contact")
ax.legend(fontsize=7)
save_figure(fig, "fig_F_1_rotation", dict(sin_rotation=C["rot"], err=C["err"]), meta,
            caption="Err per contact against the rotation of its normal since gamma = 0")
print(f"{C['contacts']} contacts present at gamma = 0 and {C['gamma_end']:.3f}: median Err "
      f"{C['median_err']:.2e}, median |sin rotation| {C['median_rot']:.2e}; correlation of logs "
      f"{C['corr']:.2f}")
print(f"with projection, final state: max Err = {aps.final_err(proj):.2e}")

# %% [markdown]
# ## Where we differ
# Read against the thesis: if max Err without the projection grows with strain far above
# 3e-16 and follows the rotation of the contacts, the second term of Eq. (4.10) is *not*
# numerically zero along an AQS path in this kernel.  With the projection applied, Err is
# round-off (a few 1e-16), which is what the thesis's Fig. F.1 shows; we then read the
# thesis's figure as computed with the projected history (or with a history rotated with the
# contact), not with the plain integral its text describes, and Chapter 4 uses the projection.
# The stored verdict of claim C18 (validation/test_ch4_aqs.py on the same runs):

# %%
print_claims("C18")
