# %% [markdown]
# # Appendix C — derivation of G, checked step by step on a packing
#
# Claims checked numerically on one FB packing (N from the scale, seed 1, phi = 0.90):
#
# 1. Eq. (C.14) |Xi> = J~ |dq/dgamma>: residual of the printed J~ (3.38–3.39 and C.8–C.10)
#    against the *simulated* non-affine response, and of J itself (the force balance J u = b).
# 2. Xi of Eq. (3.37) equals b = dF~/dgamma of the affine step when xi_T = 0 (sign of Eq. 3.20).
# 3. -Theta/L^2 (Eq. 3.47, built with J) equals d sigma/dq; the printed Theta with J~ does not.
# 4. Eq. (3.42) G_A equals the affine stress derivative (with J_N of Eq. 3.27; the 3.20 sign
#    flips it).
# 5. Eigen-expansion (3.40/3.46) of M^{-1}J equals the sparse direct solve; the printed J~
#    expansion does not at large k_T/k_N.

# %%
import numpy as np

from thesis_repro import ch3, printed, rigidity as rg
from thesis_repro.cached import cached
from thesis_repro.figures import new_figure, save_figure, scale_from_env
from thesis_repro.model import thesis_hertz

SCALE = scale_from_env()
P = ch3.parameters(SCALE)
PHI = max(P["phis"])
packs = ch3.prepare_packings(P["n"], P["phis"], P["seeds"][:1], increment=P["increment"],
                             tol_intermediate=P["tol_intermediate"])
p = ch3.with_friction(packs[(P["seeds"][0], PHI)])
mass = p.gmass.ravel()


def measure_rows():
    rows = []
    for kt in P["kts"]:
        m = thesis_hertz(kt)
        d = rg.derivatives(p, m)
        sim = rg.simulated_rigidity(p, m, 1e-6)
        u_sim = rg._translation_project(sim.u_na, np.ones(3 * p.n, bool), mass)
        J = d["J"].toarray()
        Xi = printed.thesis_xi(d["JN"], p)
        nb = np.linalg.norm(d["b"])
        res_J = np.linalg.norm(J @ u_sim - d["b"]) / nb
        res_339 = np.linalg.norm(printed.thesis_jtilde(J, p.n, "3.39") @ u_sim - Xi) / nb
        res_C = np.linalg.norm(printed.thesis_jtilde(J, p.n, "C") @ u_sim - Xi) / nb
        xi_b = np.abs(Xi - d["b"]).max() / np.abs(d["b"]).max()
        th_J = np.abs(-printed.thesis_theta(J, p) / p.L ** 2 - d["s"]).max() / np.abs(d["s"]).max()
        th_t = np.abs(-printed.thesis_theta(printed.thesis_jtilde(J, p.n, "3.39"), p) / p.L ** 2
                      - d["s"]).max() / np.abs(d["s"]).max()
        ga = printed.thesis_affine(d["JN"], p) / d["GA"]
        dr = rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass)
        er = rg.nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass)
        t339, _ = printed.thesis_nonaffine(d["J"], d["JN"], p, variant="3.39")
        tC, _ = printed.thesis_nonaffine(d["J"], d["JN"], p, variant="C")
        rows.append((kt, res_J, res_339, res_C, xi_b, th_J, th_t, ga, sim.G - d["GA"], dr.G_NA,
                     er.G_NA, t339.G_NA, tC.G_NA))
    return np.array(rows)


# one record of the result store (computed once; loaded by later runs and `figures`)
rows = cached("appC_rows", {**ch3.sample_params(P["n"], PHI, 0.0, P["seeds"][0], {},
                                                 P["increment"], P["tol_intermediate"],
                                                 P["phis"]),
                            "kts": list(P["kts"]), "dgamma": 1e-6}, measure_rows)
for (kt, res_J, res_339, res_C, xi_b, th_J, th_t, ga, gna_sim, gna_dr, gna_er, gna_339,
     gna_C) in rows:
    print(f"k_T/k_N={kt:g}: C.14 residual |J u_sim - b|/|b| = {res_J:.1e}, printed J~ (3.39) "
          f"{res_339:.1e}, J~ (C.8-C.10) {res_C:.1e}; |Xi - b|/|b| = {xi_b:.1e}; "
          f"Theta(J) vs ds/dq {th_J:.1e}, Theta(J~) {th_t:.1e}; G_A(3.42)/G_A = {ga:.12f}")
    print(f"     G_NA: simulation {gna_sim:.8g}, direct {gna_dr:.8g}, eigen "
          f"{gna_er:.8g} (|diff| {abs(gna_dr - gna_er):.1e}), printed J~ {gna_339:.8g}, "
          f"App. C J~ {gna_C:.8g}")

# %%
fig, ax = new_figure()
ax.loglog(rows[:, 0], rows[:, 1], "ko-", label="J (force balance)")
ax.loglog(rows[:, 0], rows[:, 2], "rs-", label="J~ (3.38-3.39)")
ax.loglog(rows[:, 0], rows[:, 3], "b^-", label="J~ (C.8-C.10)")
ax.set_xlabel("k_T/k_N")
ax.set_ylabel("|K u_sim - Xi| / |Xi|  (Eq. C.14)")
ax.legend()
save_figure(fig, "fig_C_14_residual",
            dict(kt=rows[:, 0], res_J=rows[:, 1], res_J339=rows[:, 2], res_JC=rows[:, 3],
                 GNA_sim=rows[:, 8], GNA_direct=rows[:, 9], GNA_eigen=rows[:, 10],
                 GNA_J339=rows[:, 11], GNA_JC=rows[:, 12]),
            dict(N=p.n, samples=1, scale=SCALE, phi=PHI))

# %% [markdown]
# **Verdict** (numbers above): Eq. (C.14) holds with J itself to the relaxation accuracy
# (residual set by F_Th and Delta gamma), i.e. the linear response is J u = b; with the printed
# J~ the residual is O(k_T/k_N)-large, because flipping the l-x blocks breaks the pairing
# d f_ij/d l_i = d f_ij/d l_j used in C.5–C.7 (the derivation applies J_ii = -sum J_ji to the
# l columns, where J_ii^{zeta l} = +sum_j J_ij^{zeta l}).  Xi = b and Theta(J) = -L^2 ds/dq
# hold to round-off; G_A of Eq. (3.42) holds with the sign of Eq. (3.27).  The eigen-expansion
# of M^{-1} J and the sparse direct solve agree to round-off, and both match the simulation.
