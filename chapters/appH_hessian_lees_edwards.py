# %% [markdown]
# # Appendix H.2 — the Hessian stays symmetric across sheared Lees–Edwards images
#
# **Thesis claim.** For a pair that interacts through an image in x (Eq. H.22) or through the
# sheared image in y (r_ij = r_i - r_j + L e_y + gamma L e_x, Eq. H.26), r_ji = -r_ij and
# xi_N,ij = xi_N,ji (H.24–H.29): the Hessian depends on gamma through those pairs but remains
# symmetric, H_ij^{ab} = H_ji^{ba}.
#
# Why it matters: the Hessian's eigenvalues (Ch. 4: lambda_min, the rigidity of Eq. 4.49) are
# only real and its eigenvectors only orthogonal if H is symmetric, and under shear every pair
# that crosses the top or bottom boundary interacts with an image displaced by gamma L.  The
# thesis argues the symmetry on paper; here it is measured on real states, together with the
# checks that H is the derivative of the forces the simulation uses.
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
from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env

SCALE = scale_from_env()
meta, rows = aps.lees_edwards_hessian(SCALE)
for r in rows:
    print(f"{r['label']}: gamma = {r['gamma']:.3f}, pairs {r['pairs']} (x-image {r['x_image']}, "
          f"sheared y-image {r['y_image']}); max|H - H^T| = {r['asym_all']:.1e} (image pairs "
          f"{r['asym_image']:.1e}); max|H - J_fd| on {r['fd_columns']} image-grain columns = "
          f"{r['fd_err']:.1e} k_N (Err = {r['err_f1']:.0e}); relabel onto image: "
          f"{r['relabel']:.1e}; H(gamma+1) - H(gamma): {r['period']:.1e}")

# %% [markdown]
# Reading the lines: max |H - H^T| is the symmetry of the whole matrix and of the blocks of
# image pairs alone; max |H - J_fd| compares H with central finite differences of the force
# kernel on every coordinate of a grain in an image pair (the FD error of step 1e-5 is below
# 1e-9 k_N, so anything near that is agreement); the relabelling and the period are exact
# identities of the geometry and should be at round-off.  The same identities are asserted in
# `tests/test_hessian.py`.
#
# ## Figure H.2 (measured): Hessian block of a sheared-image pair against gamma
# One pair that interacts through the sheared y image (Eq. H.26), under affine shear
# gamma_0 - 0.01 ... gamma_0 + 0.01 (unrelaxed; the pair stays in contact): the xx, xy, yy, xl
# elements of H_ij (lines) change with gamma through r_ij, and the same pair with grain j
# relabelled onto its image (an interior pair, symbols) has identical elements; H_ij = H_ji^T
# throughout.

# %%
B = aps.image_pair_block(SCALE)
gam, el, el_rel = B["gamma"], B["el"], B["el_relabelled"]
fig, ax = new_figure()
for kk, name in enumerate(("xx", "xy", "yy", "xl")):
    line, = ax.plot(gam, el[:, kk], "-", label=f"H_ij^{name} through the sheared image")
    ax.plot(gam, el_rel[:, kk], "o", ms=3, mfc="none", color=line.get_color(),
            label=f"H_ij^{name} relabelled interior pair")
ax.set(xlabel="gamma (affine)", ylabel="H_ij [k_N]")
ax.legend(fontsize=7)
save_figure(fig, "fig_H_2", dict(gamma=gam, xx=el[:, 0], xy=el[:, 1], yy=el[:, 2], xl=el[:, 3],
                                 xx_relabelled=el_rel[:, 0], xy_relabelled=el_rel[:, 1],
                                 yy_relabelled=el_rel[:, 2], xl_relabelled=el_rel[:, 3],
                                 asym=B["asym"]), meta,
            caption="Hessian block of a pair across the Lees-Edwards boundary vs the same pair "
                    "relabelled inside the box")
print(f"pair ({B['i']}, {B['j']}) through the sheared image (k = {B['k']}): max|H_ij - H_ji^T| = "
      f"{B['asym'].max():.1e}; max|H_ij - H_ij(relabelled interior pair)| = "
      f"{abs(el - el_rel).max():.1e}; H_ij^xy varies {el[:, 1].min():.6f}..{el[:, 1].max():.6f}, "
      f"H_ij^xx {el[:, 0].min():.6f}..{el[:, 0].max():.6f} over the strain range")

# %% [markdown]
# ## What the measurement says
# Read the printed lines against the thesis's claim: across x images and sheared y images the
# Hessian should be symmetric to round-off (|H - H^T| of order 1e-16 from the summation order
# of the diagonal blocks), the finite-difference Jacobian of the force kernel to FD accuracy on
# every grain of an image pair, unchanged when a grain is relabelled onto its image, and
# periodic in gamma with period 1 (the offset gamma L modulo L).  Its elements for image pairs
# depend on gamma through r_ij (Eq. H.26) exactly as those of the equivalent interior pair do.
# For the affinely sheared, unrelaxed states xi_T was first projected on the new tangent,
# because the affine step rotates contacts and the kernel Jacobian equals H only for xi_T
# perpendicular to n (App. I).
