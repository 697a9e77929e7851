# %% [markdown]
# # Appendix H.2 — the Hessian stays symmetric across sheared Lees–Edwards images
#
# **Thesis claim.** For a pair that interacts through an image in x (Eq. H.22) or through the
# sheared image in y (r_ij = r_i - r_j + L e_y + gamma L e_x, Eq. H.26), r_ji = -r_ij and
# xi_N,ij = xi_N,ji (H.24–H.29): the Hessian depends on gamma through those pairs but remains
# symmetric, H_ij^{ab} = H_ji^{ba}.
#
# **Computation (measured, not assumed).** On the final FB state of the cached Chapter 4 run
# (N = 128, seed 1, phi = 0.90, k_T/k_N = 1, projection) and on the same configuration affinely
# sheared (unrelaxed: symmetry does not need force balance) to gamma = 0.25 and 0.5:
# 1. pairs by image type; 2. max |H - H^T| over all blocks and over blocks of image pairs;
# 3. H against central finite differences of the force kernel for every coordinate of grains in
# image pairs (kernel without the projection on a state whose xi_T is perpendicular to n — where the
# kernel Jacobian is the Hessian, App. I; step h = 1e-5, FD error < 1e-9 k_N, see tests/test_hessian.py);
# 4. relabelling: moving a grain of an image pair onto its image (x += L, or x += gamma L, y += L)
# leaves H unchanged; 5. H(gamma) = H(gamma + 1) (the offset gamma L is defined modulo L).

# %%
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np
import thesis_repro as tr
from thesis_repro import ch4_runs as runs, contacts as ct, matrices as hs
from thesis_repro.fd import jacobian_fd
from thesis_repro.figures import new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
spec = runs.quick_spec(SCALE)
model = runs.model_for("harmonic")
m_noproj = model.with_(projection=False)
base = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max).packing
H_FD = 1e-5
meta = dict(N=spec.n, samples=1, scale=SCALE, seed=spec.seed, phi=0.90, kt=1.0)


def image_types(p):
    """Per touching pair: 0 = inside the box, 1 = x image only, 2 = sheared y image."""
    g = ct.contact_geometry(p)
    raw = p.q[g.i, 0] - p.q[g.j, 0]
    ty = np.where(g.k != 0, 2, np.where(np.abs(raw - g.rx) > 1e-9, 1, 0))
    return g, ty


def check(p, label):
    g, ty = image_types(p)
    H = hs.hessian(p, model).toarray()
    asym = np.abs(H - H.T)
    blocks = lambda i, j: np.abs(H[3 * i:3 * i + 3, 3 * j:3 * j + 3] - H[3 * j:3 * j + 3, 3 * i:3 * i + 3].T).max()
    img = np.flatnonzero(ty > 0)
    asym_img = max((blocks(g.i[c], g.j[c]) for c in img), default=0.0)
    grains = np.unique(np.r_[g.i[img], g.j[img]])
    dofs = (3 * grains[:, None] + np.arange(3)).ravel()
    err_fd = ct.err_f1(p, m_noproj)
    Jfd = jacobian_fd(p, m_noproj, H_FD, dofs=dofs)
    fd = np.abs(H[:, dofs] - Jfd).max()
    # relabel: move grain j of the first y-image pair (or x-image pair) onto its image
    q = p.copy()
    c = img[np.argmax(ty[img])] if img.size else None
    if c is not None:
        j = g.j[c]
        if ty[c] == 2:
            q.q[j, 0] -= g.k[c] * p.offset
            q.q[j, 1] -= g.k[c] * p.L
        else:
            q.q[j, 0] += np.round((q.q[g.i[c], 0] - q.q[j, 0] - g.rx[c]) / p.L) * p.L
        q.contacts.qref = None
    relabel = abs(hs.hessian(q, model) - hs.hessian(p, model)).max()
    r = p.copy(); r.gamma += 1.0; r.contacts.qref = None
    period = abs(hs.hessian(r, model) - hs.hessian(p, model)).max()
    row = dict(label=label, gamma=p.gamma, pairs=len(ty), x_image=int(np.sum(ty == 1)),
               y_image=int(np.sum(ty == 2)), asym_all=asym.max(), asym_image=asym_img,
               fd_err=fd, err_f1=err_fd, relabel=relabel, period=period)
    print(f"{label}: gamma = {p.gamma:.3f}, pairs {row['pairs']} (x-image {row['x_image']}, sheared "
          f"y-image {row['y_image']}); max|H - H^T| = {asym.max():.1e} (image pairs "
          f"{asym_img:.1e}); max|H - J_fd| on {len(dofs)} image-grain columns = {fd:.1e} k_N "
          f"(Err = {err_fd:.0e}); relabel onto image: {relabel:.1e}; H(gamma+1) - H(gamma): {period:.1e}")
    return row, H


# %%
def project_history(p):
    """xi_T <- xi_T - (xi_T . n) n on every listed pair (one evaluation of the projecting kernel
    does the same), so that the no-projection kernel Jacobian equals the Hessian (App. I)."""
    from thesis_repro.geometry import pair_separation
    c = p.contacts
    rx, ry, _ = pair_separation(p.q, c.pi, c.pj, p.L, p.gamma)
    r = np.hypot(rx, ry)
    nx, ny = rx / r, ry / r
    xn = c.xi[:, 0] * nx + c.xi[:, 1] * ny
    c.xi[:, 0] -= xn * nx
    c.xi[:, 1] -= xn * ny


rows = []
r0, H0 = check(base, "FB state")
rows.append(r0)
for gam in (0.25, 0.5):
    q = base.copy()
    tr.step_strain(q, gam - q.gamma)       # affine: x += dgamma y, offset += dgamma L, xi_T kept
    q.ensure_contacts()
    project_history(q)
    rows.append(check(q, f"affine to {gam}")[0])

# %% [markdown]
# ## Figure H.2 (measured): Hessian block of a sheared-image pair against gamma
# One pair that interacts through the sheared y image (Eq. H.26), under affine shear
# gamma_0 - 0.01 ... gamma_0 + 0.01 (unrelaxed; the pair stays in contact): the xx, xy, yy, xl elements
# of H_ij (lines) change with gamma through r_ij, and the same pair with grain j relabelled onto its
# image (an interior pair, symbols) has identical elements; H_ij = H_ji^T throughout.

# %%
g, ty = image_types(base)
c = int(np.flatnonzero(ty == 2)[0])
i, j, k = int(g.i[c]), int(g.j[c]), int(g.k[c])
gam = base.gamma + np.linspace(-0.01, 0.01, 21)
el, el_rel, sym = [], [], []
for gg in gam:
    q = base.copy()
    tr.step_strain(q, gg - q.gamma)
    q.ensure_contacts()
    H = hs.hessian(q, model).toarray()
    B, Bt = H[3 * i:3 * i + 3, 3 * j:3 * j + 3], H[3 * j:3 * j + 3, 3 * i:3 * i + 3].T
    w = q.copy()
    w.q[j, 0] -= k * w.offset
    w.q[j, 1] -= k * w.L
    w.contacts.qref = None
    Hw = hs.hessian(w, model).toarray()
    el.append([B[0, 0], B[0, 1], B[1, 1], B[0, 2]])
    Bw = Hw[3 * i:3 * i + 3, 3 * j:3 * j + 3]
    el_rel.append([Bw[0, 0], Bw[0, 1], Bw[1, 1], Bw[0, 2]])
    sym.append(np.abs(B - Bt).max())
el, el_rel, sym = np.array(el), np.array(el_rel), np.array(sym)
fig, ax = new_figure()
for kk, name in enumerate(("xx", "xy", "yy", "xl")):
    line, = ax.plot(gam, el[:, kk], "-", label=f"H_ij^{name} through the sheared image")
    ax.plot(gam, el_rel[:, kk], "o", ms=3, mfc="none", color=line.get_color(),
            label=f"H_ij^{name} relabelled interior pair")
ax.set_xlabel("gamma (affine)"); ax.set_ylabel("H_ij [k_N]"); ax.legend(fontsize=7)
save_figure(fig, "fig_H_2", dict(gamma=gam, xx=el[:, 0], xy=el[:, 1], yy=el[:, 2], xl=el[:, 3],
                                 xx_relabelled=el_rel[:, 0], xy_relabelled=el_rel[:, 1],
                                 yy_relabelled=el_rel[:, 2], xl_relabelled=el_rel[:, 3], asym=sym), meta,
            caption="Hessian block of a pair across the Lees-Edwards boundary vs the same pair "
                    "relabelled inside the box")
print(f"pair ({i}, {j}) through the sheared image (k = {k}): max|H_ij - H_ji^T| = {sym.max():.1e}; "
      f"max|H_ij - H_ij(relabelled interior pair)| = {np.abs(el - el_rel).max():.1e}; "
      f"H_ij^xy varies {el[:, 1].min():.6f}..{el[:, 1].max():.6f}, H_ij^xx {el[:, 0].min():.6f}..{el[:, 0].max():.6f} over the strain range")

# %% [markdown]
# ## Verdict (numbers printed above)
# App. H.2 is confirmed by measurement: across x images and sheared y images the Hessian is
# symmetric to round-off (|H - H^T| ~ 1e-16 from the summation order of the diagonal blocks), it is
# the finite-difference Jacobian of the force kernel to FD accuracy on every grain of an image pair,
# it does not change when a grain is relabelled onto its image, and it is periodic in gamma with
# period 1 (the offset gamma L modulo L). Its elements for image pairs depend on gamma through
# r_ij (Eq. H.26) exactly as those of the equivalent interior pair do. (For the affinely sheared,
# unrelaxed states xi_T was first projected on the new tangent, because the affine step rotates
# contacts and the kernel Jacobian equals H only for xi_T perpendicular to n — App. I.)
