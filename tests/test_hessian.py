"""Hessian (Eq. 4.20, App. H) and kernel Jacobian (App. I) of the harmonic model against finite
differences of the force kernel, and the Ch. 4 linear-response pieces (|b>, <s| of the
symmetrised stress, g_A, g) against finite differences of ``evaluate_forces``.

Finite-difference tolerance: central differences with step h have truncation error
<= h^2/6 max|d^3 F/dq^3|; for harmonic contacts d^3F ~ k / r^2 with r >= d_small = 1/1.4, i.e.
<= h^2 * (1.4^2 / 6) * few; round-off is ~ eps * max|f| * Z / h.  With h = 1e-5 both are < 1e-9;
we allow 1e-8 k_N (a factor 10 margin).
"""
import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.analysis import contacts as ct, fd, matrices as mx, rigidity as rg

H_FD = 1e-5
TOL_FD = 1e-8       # see module docstring


def _sheared(model, n=64, seed=3, gamma=0.02, step=1e-3):
    p = tr.prepare(n, [0.90], model, seed=seed, increment=1e-2, tol_intermediate=1e-10,
                   relax_method="fire")[0.9]
    for _ in range(int(round(gamma / step))):
        tr.step_strain(p, step)
        tr.relax(p, model, tr.F_TH, method="fire")
    return p


@pytest.fixture(scope="module")
def proj_state():
    m = tr.thesis_harmonic(1.0)
    return m, _sheared(m)


@pytest.fixture(scope="module")
def noproj_state():
    m = tr.thesis_harmonic(1.0, projection=False)
    return m, _sheared(m)


def _crosses_sheared_boundary(p):
    return np.any(ct.contact_geometry(p).k != 0)


@pytest.mark.parametrize("which", ["proj", "noproj"])
def test_kernel_jacobian_equals_finite_differences(which, proj_state, noproj_state):
    m, p = proj_state if which == "proj" else noproj_state
    assert p.gamma > 0.019 and _crosses_sheared_boundary(p), "need pairs across sheared images"
    J = mx.jacobian(p, m).toarray()
    Jfd = fd.jacobian_fd(p, m, H_FD)
    err = np.abs(J - Jfd).max()
    assert err < TOL_FD, f"max |J - J_fd| = {err:.3e} k_N"


def test_hessian_is_printed_jacobian_and_symmetric(proj_state):
    m, p = proj_state
    H = mx.hessian(p, m)
    Jp = mx.jacobian(p, m, history=False)
    assert abs(H - Jp).max() == 0.0
    # and the App. E effective Hessian with the contact stiffnesses (same terms, other order)
    assert abs(H - mx.effective_hessian(p, m, "contact")).max() <= 8 * 2.2e-16 * abs(H).max()
    Hd = H.toarray()
    # symmetric by construction up to the summation order of duplicates (a few ulp of k_N)
    assert np.abs(Hd - Hd.T).max() < 1e-14


def test_hessian_equals_kernel_jacobian_when_history_is_tangential(proj_state):
    """App. I claim (C19 core): with xi_T perpendicular to n (Err = 0) the kernel Jacobian
    *without* projection is the Hessian.  A state relaxed with the projection has xi_T . n = 0 to
    round-off, so the no-projection kernel evaluated there must give J_fd = H to FD accuracy."""
    m, p = proj_state
    m0 = m.with_(projection=False)
    assert ct.err_f1(p, m0) < 1e-14
    H = mx.hessian(p, m0).toarray()
    Jfd = fd.jacobian_fd(p, m0, H_FD)
    err = np.abs(H - Jfd).max()
    assert err < TOL_FD, f"max |H - J_fd| = {err:.3e} k_N"


def test_jacobian_minus_hessian_history_terms(proj_state, noproj_state):
    """The difference J - H is the history term: without projection it is bounded by
    k_T max |xi_T . n| / r (c gains -k_T (xi.n) u^T / r); with projection it is n f_T^T / r and
    therefore of the size of max |f_T| / r — not round-off."""
    m, p = noproj_state
    g = ct.contact_geometry(p, m)
    xin = np.abs(np.sum(g.xi * g.n, axis=1))
    bound = m.kt * np.max(xin / g.r) * 2 * (1 + 1e-9)      # two contacts may share an entry
    d = abs(mx.jacobian(p, m) - mx.hessian(p, m)).max()
    assert d <= bound
    mp, pp = proj_state
    gp = ct.contact_geometry(pp, mp)
    ft = mp.kt * np.hypot(gp.xi[:, 0], gp.xi[:, 1]) / gp.r
    dp = abs(mx.jacobian(pp, mp) - mx.hessian(pp, mp)).max()
    assert 0.5 * ft.max() <= dp <= 2 * ft.max() * (1 + 1e-9), (dp, ft.max())


def test_translational_zero_modes(proj_state):
    m, p = proj_state
    H = mx.hessian(p, m)
    J = mx.jacobian(p, m)
    n = p.n
    for a in (0, 1):
        e = np.zeros((n, 3))
        e[:, a] = 1.0
        assert np.abs(H @ e.ravel()).max() < 1e-14
        assert np.abs(J @ e.ravel()).max() < 1e-14


def test_hessian_lees_edwards_periodic_in_gamma(proj_state):
    """App. H.2: images enter only through r_ij; shifting the offset by a full box (gamma + 1)
    maps every image onto an image, so H is unchanged (bit for bit up to the floor rounding)."""
    m, p = proj_state
    q = p.copy()
    q.gamma += 1.0
    q.contacts.qref = None
    d = abs(mx.hessian(p, m) - mx.hessian(q, m)).max()
    assert d < 1e-12


def test_frictionless_hertz_hessian_equals_fd():
    m = tr.ContactModel("hertz", kt=0.0)
    p = tr.prepare(32, [0.90], m, seed=5, increment=1e-2, tol_intermediate=1e-10)[0.9]
    tr.step_strain(p, 0.05)
    tr.relax(p, m, tr.F_TH, method="fire")
    H = mx.hessian(p, m).toarray()
    # Hertz: d^3 f / d xi^3 = (3/8) k_N xi^{-3/2} grows for shallow contacts, so the FD step and
    # the truncation bound h^2/6 * (3/8) xi_min^{-3/2} follow the shallowest overlap
    xmin = ct.contact_geometry(p, m).xn.min()
    h = min(1e-6, 0.1 * xmin)
    Jfd = fd.jacobian_fd(p, m, h)
    tol = 10 * (h**2 / 6 * 0.375 * xmin**-1.5 + 1e-16 * 10 / h) + 1e-10
    assert np.abs(H - Jfd).max() < tol


@pytest.mark.parametrize("which", ["proj", "noproj"])
def test_affine_force_derivative_and_stress_gradient_fd(which, proj_state, noproj_state):
    m, p = proj_state if which == "proj" else noproj_state
    h = H_FD
    # |b> = dF~/dgamma of the affine step, xi_T frozen (dq = 0)
    Fs, Ss = [], []
    for sg in (1, -1):
        q = p.copy()
        tr.step_strain(q, sg * h)
        F, obs = tr.evaluate_forces(q, m, update=False)
        Fs.append(F.ravel())
        Ss.append(obs["sigma_sym"])
    b_fd = (Fs[0] - Fs[1]) / (2 * h)
    b = mx.affine_force_derivative(p, m, matrix="jacobian")
    assert np.abs(b - b_fd).max() < TOL_FD
    gA_fd = (Ss[0] - Ss[1]) / (2 * h)
    assert abs(mx.affine_rigidity(p, m, stress="sym", matrix="jacobian") - gA_fd) < TOL_FD
    # <s| = d sigma / dq with the history advanced by the displacement
    s = mx.stress_gradient(p, m, stress="sym", matrix="jacobian")
    rng = np.random.default_rng(0)
    for d in rng.choice(3 * p.n, 12, replace=False):
        vals = []
        for sg in (1, -1):
            q = p.copy()
            dq = np.zeros((p.n, 3))
            dq.flat[d] = sg * h
            q.q += dq
            _, obs = tr.evaluate_forces(q, m, update=False, dq=dq)
            vals.append(obs["sigma_sym"])
        # stress is a pair sum divided by L^2 ~ 70: the FD tolerance scales down accordingly
        assert abs(s[d] - (vals[0] - vals[1]) / (2 * h)) < TOL_FD


def test_rigidity_solve_equals_eigen_expansion(proj_state):
    m, p = proj_state
    g1 = rg.rigidity(p, m, matrix="hessian", stress="sym", method="solve").G
    g2 = rg.rigidity(p, m, matrix="hessian", stress="sym", method="eig").G
    # both solve the same linear system; condition number ~ lambda_max / lambda_min ~ 1e2
    assert abs(g1 - g2) < 1e-11


def test_lambda_min_dense_equals_shift_invert(proj_state):
    m, p = proj_state
    l1 = rg.lambda_min(p, m, method="dense")
    l2 = rg.lambda_min(p, m, method="shift-invert")
    assert l1 > 0 and abs(l1 - l2) < 1e-10 * max(1.0, l1)


def test_bad_input():
    p = tr.new_packing(8, 0.5, seed=0)
    with pytest.raises(ValueError, match="model"):
        mx.hessian(p, "hooke")
    with pytest.raises(ValueError, match="h must"):
        fd.jacobian_fd(p, tr.thesis_harmonic(), h=0.0)
    with pytest.raises(ValueError, match="matrix"):
        rg.rigidity(p, tr.thesis_harmonic(), matrix="dense")
    with pytest.raises(ValueError, match="method"):
        rg.rigidity(p, tr.thesis_harmonic(), method="svd")
    with pytest.raises(ValueError, match="stress"):
        rg.rigidity(p, tr.thesis_harmonic(), stress="yx")


def test_assembly_equals_numpy_reference_and_slicing(proj_state):
    """The numba assembly gives the same matrix as a plain numpy COO assembly of the four
    blocks -K, -K D, -D K, -D K D (the same terms in the same order: equal bit for bit); the
    reduced assembly on an index equals slicing the full matrix."""
    import scipy.sparse as sp
    m, p = proj_state
    g = ct.contact_geometry(p, m)
    K = mx.contact_matrices(g, m, "jacobian")
    J = mx.assemble(g, K, p.n)
    D = np.array([-1.0, -1.0, 1.0])
    a = np.arange(3)
    rows, cols, vals = [], [], []
    for (bi, bj), B in zip(((g.i, g.i), (g.i, g.j), (g.j, g.i), (g.j, g.j)),
                           (-K, -K * D, -D[:, None] * K, -D[:, None] * K * D)):
        rows.append((3 * bi[:, None, None] + a[None, :, None] + 0 * a[None, None, :]).ravel())
        cols.append((3 * bj[:, None, None] + a[None, None, :] + 0 * a[None, :, None]).ravel())
        vals.append(B.ravel())
    J0 = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=J.shape).tocsr()
    assert abs(J - J0).max() == 0.0
    dofs = ct.active_dofs(p, m, geometry=g)
    pin, keep = rg._pinned(dofs)
    idx = np.full(3 * p.n, -1, np.int64)
    idx[dofs[keep]] = np.arange(keep.size)
    Jk = mx.assemble(g, K, p.n, index=idx, size=keep.size, fmt="csc")
    assert abs(Jk - J0[dofs][:, dofs][keep][:, keep]).max() < 1e-15


@pytest.mark.parametrize("matrix", ["hessian", "jacobian"])
def test_refined_solve_equals_direct_solve(proj_state, matrix):
    """g from an approximate inverse refined iteratively (the LU of H + 1e-6 I, or of the matrix
    of a state displaced by 1e-7 d) equals g from a direct dense solve of the pinned system.
    Tolerance: both are backward stable solves of a system with condition number
    lambda_max / lambda_min ~ 1e2..1e3, so |Delta g| ~ 1e3 * eps * |g_NA| < 1e-12 k_N."""
    m, p = proj_state
    r0 = rg.rigidity(p, m, matrix=matrix, stress="sym")
    g0, M, dofs = r0.G, r0.M, r0.dofs
    pin, keep = rg._pinned(dofs)
    Ms = M[dofs][:, dofs].toarray()
    b = mx.affine_force_derivative(p, m, matrix=matrix)[dofs]
    uk = np.linalg.solve(Ms[np.ix_(keep, keep)], b[keep])
    u = np.zeros(3 * p.n)
    u[dofs[keep]] = uk
    g_dense = r0.G_A + mx.stress_gradient(p, m, stress="sym", matrix=matrix) @ u
    # approximate inverses: shifted LU, and the pinned LU of a displaced state
    lam, solver = rg.lambda_min(p, m, method="shift-invert", return_solver=True)
    q = p.copy()
    q.q[:, :2] += 1e-7 * np.random.default_rng(0).standard_normal((p.n, 2))
    Mq = (mx.hessian(q, m) if matrix == "hessian" else mx.jacobian(q, m))
    fac = rg.PinnedFactor(Mq[dofs][:, dofs][keep][:, keep].tocsc(), dofs, pin, keep)
    for approx in (solver, fac.solve):
        r1 = rg.rigidity(p, m, matrix=matrix, stress="sym", approx=approx)
        assert r1.factor is None          # no new factorization was needed
        assert abs(r1.G - g_dense) < 1e-12, (r1.G, g_dense)
        # the relaxation field in the gauge of the pinned solve
        assert np.abs(r1.u - u).max() < 1e-9 * np.abs(u).max()
    assert abs(g0 - g_dense) < 1e-12
