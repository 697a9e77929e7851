"""Unit tests of thesis_repro.analysis.rigidity: direct solve, eigen-expansion, thesis formula pieces,
simulated G.  Derivatives are cross-checked against central differences of the force kernel
(tests/fd_reference.py), independent of thesis_repro.analysis.matrices."""
import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.analysis import matrices as mx
from thesis_repro.analysis import printed, rigidity as rg
from thesis_repro.protocols.shear import simulated_rigidity

import fd_reference as fd


@pytest.fixture(scope="module")
def packs():
    snaps = tr.prepare(32, [0.90], tr.ContactModel(normal="hertz"), seed=5, increment=2e-2,
                       tol_intermediate=1e-10)
    p = snaps[0.90]
    tr.switch_on_friction(p)
    return p


@pytest.mark.parametrize("kt", [1e-4, 1.0, 10.0])
def test_direct_equals_eigen_expansion(packs, kt):
    m = tr.thesis_hertz(kt)
    d = rg.derivatives(packs, m)
    mass = packs.gmass.ravel()
    dr = rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass)
    er = rg.nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass)
    # same linear system, two solvers: agreement limited by the condition number of J
    # (lambda_max/lambda_min ~ 1e6 at k_T = 1e-4, N = 32) times eps -> 1e-8 relative
    assert abs(dr.G_NA - er.G_NA) <= 1e-8 * abs(dr.G_NA), (dr.G_NA, er.G_NA)
    assert np.linalg.norm(dr.u - er.u) <= 1e-7 * np.linalg.norm(dr.u)
    assert dr.residual < 1e-10
    # centre-of-mass frame (the M-weighted complement of the translations)
    for a in (0, 1):
        assert abs(np.sum(mass[a::3] * dr.u[a::3])) < 1e-10 * np.abs(dr.u).sum()
    assert np.isclose(er.G_I + er.G_II, er.G_NA, rtol=1e-12, atol=1e-15)


def test_direct_equals_pseudo_inverse(packs):
    m = tr.thesis_hertz(1e-2)
    d = rg.derivatives(packs, m)
    J = d["J"].toarray()
    u_pinv = np.linalg.lstsq(J, d["b"], rcond=1e-12)[0]
    dr = rg.nonaffine_direct(d["J"], d["b"], d["s"])
    assert np.isclose(d["s"] @ u_pinv, dr.G_NA, rtol=1e-8)


@pytest.mark.parametrize("kt", [1e-4, 2.0])
def test_derivatives_match_kernel_finite_differences(packs, kt):
    m = tr.thesis_hertz(kt)
    d = rg.derivatives(packs, m)
    # central differences with h = 1e-7: error ~ h^2 F''' + eps |F| / h ~ 1e-9 relative
    assert np.allclose(d["b"], fd.affine_force_fd(packs, m), atol=1e-7 * np.abs(d["b"]).max())
    assert np.allclose(d["s"], fd.stress_gradient_fd(packs, m),
                       atol=1e-7 * np.abs(d["s"]).max())
    assert np.isclose(d["GA"], fd.affine_stress_fd(packs, m), rtol=1e-6)
    Jfd = fd.jacobian_fd(packs, m)
    dr_fd = rg.nonaffine_direct(Jfd, fd.affine_force_fd(packs, m), fd.stress_gradient_fd(packs, m))
    dr = rg.nonaffine_direct(d["J"], d["b"], d["s"])
    # FD error 1e-7 relative amplified by cond(J) restricted to the response (~1e2 here)
    assert np.isclose(dr.G_NA, dr_fd.G_NA, rtol=1e-4), (dr.G_NA, dr_fd.G_NA)


def test_thesis_vectors_at_zero_history(packs):
    m = tr.thesis_hertz(1e-2)
    d = rg.derivatives(packs, m)
    Xi = printed.thesis_xi(d["JN"], packs)
    # xi_T = 0: the affine step creates no tangential force, so Xi (3.37, sign of 3.20) = b
    assert np.allclose(Xi, d["b"], atol=1e-12 * np.abs(d["b"]).max())
    Th = printed.thesis_theta(d["J"], packs)      # Theta of Eq. 3.47 built with J itself
    # -Theta/L^2 = d sigma/dq up to the f^x term that sums to F^x ~ F_Th at force balance
    assert np.allclose(-Th / packs.L ** 2, d["s"], atol=1e-10 * np.abs(d["s"]).max())
    assert np.isclose(printed.thesis_affine(d["JN"], packs), d["GA"], rtol=1e-12)
    assert np.isclose(printed.thesis_affine(d["JN"], packs, sign="3.20"), -d["GA"], rtol=1e-12)


def test_jtilde_flips_only_printed_blocks(packs):
    J = mx.jacobian(packs, tr.thesis_hertz(1.0)).toarray()
    n = packs.n
    A = printed.thesis_jtilde(J, n, "3.39").reshape(n, 3, n, 3)
    C = printed.thesis_jtilde(J, n, "C").reshape(n, 3, n, 3)
    B = J.reshape(n, 3, n, 3)
    i = np.arange(n)
    flip = np.zeros((n, 3, n, 3), bool)
    flip[i, 2, i, 0] = flip[i, 2, i, 1] = True
    assert np.array_equal(C, np.where(flip, -B, B))
    off = np.zeros((n, 3, n, 3), bool)
    off[:, 0:2, :, 2] = True
    off[i, :, i, :] = False
    assert np.array_equal(A, np.where(flip | off, -B, B))
    with pytest.raises(ValueError):
        printed.thesis_jtilde(J, n, "3.40")


def test_simulated_rigidity_matches_direct(packs):
    m = tr.thesis_hertz(1.0)
    lr = rg.linear_response(packs, m, eigen=False, thesis=False)
    sim = simulated_rigidity(packs, m, 1e-6)
    # linear response: nonlinear corrections O(dgamma) ~ 1e-6 relative; FB threshold
    # F_Th/(lambda_min dgamma) ~ 1e-14/(1e-3 * 1e-6) ~ 1e-5 absolute in u -> 1e-4 relative in G
    assert np.isclose(sim.G, lr["G_direct"], rtol=1e-4), (sim.G, lr["G_direct"])
    assert sim.residual < tr.F_TH
    mass = packs.gmass.ravel()
    u_sim = rg._translation_project(sim.u_na, np.arange(sim.u_na.size), mass)
    # same bound for the displacement field (Eq. 3.40 LHS vs the response of J u = b)
    assert np.linalg.norm(u_sim - lr["u_direct"]) < 1e-3 * np.linalg.norm(lr["u_direct"])


@pytest.mark.parametrize("dg", [0.0, 0.1, np.nan])
def test_bad_dgamma(packs, dg):
    with pytest.raises(ValueError):
        simulated_rigidity(packs, tr.thesis_hertz(1.0), dg)


def test_direct_rejects_floppy_block():
    # a block-diagonal J with an extra zero mode that pinning cannot remove
    J = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    J[5, 5] = 0.0
    J[4, 5] = 1e-30
    with pytest.raises(ValueError):
        rg.nonaffine_direct(J, np.ones(6), np.ones(6), pin=False)


def test_translation_projection_takes_indices_or_mask():
    """The centre-of-mass gauge removes the mass-weighted mean x and y displacement of the
    solved grains; a boolean mask over the 3N coordinates selects the same grains as their
    indices (a mask read as indices would remove the mean of coordinate 1 only)."""
    rng = np.random.default_rng(3)
    u, mass = rng.normal(size=30), rng.uniform(0.5, 1.0, 30)
    a = rg._translation_project(u, np.arange(30), mass)
    b = rg._translation_project(u, np.ones(30, bool), mass)
    assert np.array_equal(a, b)
    for c in (0, 1):                       # exact up to the round-off of one weighted mean
        assert abs(np.sum(mass[c::3] * a[c::3])) < 64 * np.finfo(float).eps * np.sum(mass[c::3] * abs(u[c::3]))
    assert np.array_equal(a[2::3], u[2::3])   # rotations l = d theta / 2 are not shifted


@pytest.mark.parametrize("kt", [1e-4, 1.0])
def test_one_rigidity_eig_equals_solve_for_the_jacobian(packs, kt):
    """rigidity(matrix="jacobian", method="eig") is Eq. (3.40)'s expansion in the modes of
    M^{-1} J; it solves the same J u = b as the pinned direct solve.  Tolerance as for
    nonaffine_eigen above: condition number of J (~1e6 at k_T = 1e-4, N = 32) times eps."""
    m = tr.thesis_hertz(kt)
    mass = packs.gmass.ravel()
    rs = rg.rigidity(packs, m, matrix="jacobian", method="solve", mass=mass)
    re = rg.rigidity(packs, m, matrix="jacobian", method="eig", mass=mass)
    assert re.G_A == rs.G_A
    assert abs(re.G_NA - rs.G_NA) <= 1e-8 * abs(rs.G_NA), (rs.G_NA, re.G_NA)
    assert np.linalg.norm(re.u - rs.u) <= 1e-7 * np.linalg.norm(rs.u)
    assert re.residual < 1e-9 and re.method == "eig"
