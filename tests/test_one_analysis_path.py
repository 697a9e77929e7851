"""One analysis path for both contact laws: the merged matrices and rigidity reproduce what the
two former stacks computed (the Hertz/Ch. 3 one and the harmonic/Ch. 4 one), on sheared states
with tangential history (xi_T != 0) and pairs across the sheared images.

States: one frictionless FB packing (N = 64, phi = 0.90) sheared by 3 steps of 1e-3 with
Hooke/linear (projection on and off), Hertz/linear and Hertz/Hertz-scaled laws.

* The harmonic stack built its per-contact blocks (A, b, c, s) with its own formulas; they are
  frozen below (:func:`_frozen_blocks`, the App. H.1 / I.2 elements plus the history terms) and
  compared with :func:`thesis_repro.analysis.matrices.contact_matrices` of every kind.
* The Hertz stack's effective Hessian (App. E, Eq. E.2, an independent formula) equals the
  Hessian of Eq. (4.20), for the Hertz-scaled spring as well.
* The two stresses: s_xy - s_sym against finite differences of the kernel's
  sigma_xy - sigma_sym.
* rigidity(): the Ch. 3 reading (Jacobian, sigma_xy, centre-of-mass gauge) equals the former
  direct solve of rigidity.linear_response; the Ch. 4 reading (Hessian or Jacobian, sigma_sym)
  equals G_A + s . u of a dense solve.

Measured before the former modules were removed (same states, this machine): every matrix and
vector of the merged path equal to the former ones within 1.1e-14 relative, G and g within
1e-15 relative, lambda_min (dense) within 7e-15.

Tolerance of the element comparisons: the same formulas evaluated in another order of
floating-point operations agree to a few ulp of the largest entry; we allow 64 eps max|X|.
"""
import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.analysis import contacts as ct, fd, matrices as mx, rigidity as rg
from thesis_repro.kernel.geometry import image_separation_exact

EPS = np.finfo(float).eps
RT = 64 * EPS       # see module docstring


@pytest.fixture(scope="module")
def base():
    """One frictionless FB packing (N = 64, phi = 0.90) that every contact law then shears."""
    return tr.prepare(64, [0.90], tr.ContactModel(normal="hertz"), seed=3, increment=1e-2,
                      tol_intermediate=1e-10, relax_method="fire")[0.9]


def _sheared(p0, model, gamma=0.003, step=1e-3):
    """Shear steps relaxed with the tangential spring on: xi_T != 0, pairs across the image."""
    p = p0.copy()
    for _ in range(int(round(gamma / step))):
        tr.step_strain(p, step)
        tr.relax(p, model, tr.F_TH, method="fire")
    return p


MODELS = {
    "hooke_proj": tr.thesis_harmonic(1.0, damping="none"),
    "hooke_noproj": tr.thesis_harmonic(1.0, projection=False, damping="none"),
    "hertz_linear": tr.ContactModel(normal="hertz", kt=0.5, tangential="linear"),
    "hertz_hertz": tr.thesis_hertz(0.1, damping="none"),
}


_STATES = {}


@pytest.fixture(scope="module", params=sorted(MODELS))
def state(request, base):
    return _state(request.param, base)


def _state(name, base):
    """The sheared state of one law, built once per module."""
    if name not in _STATES:
        m = MODELS[name]
        p = _sheared(base, m)
        assert np.abs(p.contacts.xi).max() > 1e-6, "need tangential history"
        assert np.any(ct.contact_geometry(p, m).k != 0), "need pairs across the sheared image"
        _STATES[name] = (name, m, p)
    return _STATES[name]


def _rel(a, b):
    a = a.toarray() if hasattr(a, "toarray") else np.asarray(a)
    b = b.toarray() if hasattr(b, "toarray") else np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _frozen_blocks(g, model, kind):
    """The harmonic stack's per-contact blocks (A, b, c, s) = d(f, tau)/d(dr, dl), written as it
    wrote them (linear tangential spring only): "hessian" (Eq. 4.20), "jacobian" (the kernel's
    derivative with the history terms), "affine" (history frozen)."""
    n, u, r = g.n, g.u, g.r
    P = np.eye(2)[None] - n[:, :, None] * n[:, None, :]
    A = -g.dfn[:, None, None] * n[:, :, None] * n[:, None, :] + (g.fn / r)[:, None, None] * P
    m_ = len(r)
    kt = model.kt
    b, c, s = np.zeros((m_, 2)), np.zeros((m_, 2)), np.zeros(m_)
    xi = g.xi
    xin = np.sum(xi * n, axis=1)
    fT = -kt * (xi - xin[:, None] * n) if model.projection else -kt * xi
    if kind == "hessian":
        return A - kt * P, -kt * u, -kt * u, np.full(m_, -kt)
    if model.projection:
        Pxi = xi - xin[:, None] * n
        rot = kt * (n[:, :, None] * Pxi[:, None, :] + xin[:, None, None] * P) / r[:, None, None]
    else:
        rot = np.zeros((m_, 2, 2))
    c_rot = np.einsum("pa,pab->pb", np.stack([-fT[:, 1], fT[:, 0]], axis=1), P) / r[:, None]
    if kind == "jacobian":
        AT = -kt * P + rot
        return A + AT, -kt * u, np.einsum("pa,pab->pb", u, AT) + c_rot, np.full(m_, -kt)
    return A + rot, b, np.einsum("pa,pab->pb", u, rot) + c_rot, s


def test_contact_geometry_is_the_kernels_error_free_image(state):
    """r_ij of the one contact-geometry pass equals the error-free image sum that Err (Eq. F.1)
    used before (geometry.image_separation_exact), bit for bit."""
    _, m, p = state
    g = ct.contact_geometry(p, m)
    rx, ry = image_separation_exact(p.q, g.i, g.j, p.L, p.offset, g.rx)
    assert np.array_equal(rx, g.rx) and np.array_equal(ry, g.ry)


@pytest.mark.parametrize("name", ["hooke_proj", "hooke_noproj", "hertz_linear"])
def test_contact_matrices_equal_the_frozen_harmonic_blocks(name, base):
    """(the harmonic stack covered the linear tangential spring only)"""
    _, m, p = _state(name, base)
    g = ct.contact_geometry(p, m)
    for kind in ("hessian", "jacobian", "affine"):
        A, b, c, s = _frozen_blocks(g, m, kind)
        K = mx.contact_matrices(g, m, kind)
        scale = np.abs(K).max()
        for got, ref in ((K[:, :2, :2], A), (K[:, :2, 2], b), (K[:, 2, :2], c), (K[:, 2, 2], s)):
            assert np.abs(got - ref).max() <= RT * scale, (name, kind)


def test_hessian_eq_4_20_is_history_free_jacobian_and_effective_hessian(state):
    """For every law, Hertz-scaled spring included: H (Eq. 4.20) = J at xi_T = 0 (same code
    path, exactly) = the App. E effective Hessian with the contact stiffnesses (independent
    formula, to round-off), symmetric."""
    _, m, p = state
    H = mx.hessian(p, m)
    assert abs(H - mx.jacobian(p, m, history=False)).max() == 0.0
    assert _rel(mx.effective_hessian(p, m, "contact"), H) <= RT
    assert mx.is_symmetric(H, rtol=RT)


def test_stress_gradients_against_each_other(state):
    """sigma_xy (Eq. 3.16) and sigma_sym (Eq. 4.15) are different stresses; the difference of
    their analytic gradients matches central differences (h = 1e-6, error ~ eps |sigma| / h
    ~ 1e-12) of the kernel's sigma_xy - sigma_sym, on every seventh coordinate (x, y and l)."""
    _, m, p = state
    diff = mx.stress_gradient(p, m, stress="xy") - mx.stress_gradient(p, m, stress="sym")
    h = 1e-6
    n = p.n
    for c in range(0, 3 * n, 7):
        vals = []
        for sg in (1.0, -1.0):
            dq = np.zeros((n, 3))
            dq.flat[c] = sg * h
            q = p.copy()
            q.q += dq
            _, obs = tr.evaluate_forces(q, m, v=np.zeros((n, 3)), dq=dq, update=False)
            vals.append(obs["sigma_xy"] - obs["sigma_sym"])
        assert abs(diff[c] - (vals[0] - vals[1]) / (2 * h)) <= 1e-8 * max(np.abs(diff).max(), 1)


def test_affine_rigidity_sym_against_fd(state):
    """G_A of the symmetrised stress against a central difference of the kernel's sigma_sym along
    the affine step (h = 1e-7: truncation ~h^2 |sigma'''| ~ 1e-14, round-off ~eps/h ~ 1e-9)."""
    _, m, p = state
    ga = mx.affine_rigidity(p, m, stress="sym")
    assert abs(ga - fd.affine_rigidity_fd(p, m, 1e-7, stress="sym")) <= 1e-7 * abs(ga)


def test_rigidity_ch3_reading_equals_linear_response(state):
    """rigidity(matrix="jacobian", stress="xy", mass=M) is the direct solve of Ch. 3's
    linear_response (the same terms and solver: equal to round-off of the summation order)."""
    _, m, p = state
    r = rg.rigidity(p, m, matrix="jacobian", stress="xy", mass=p.gmass.ravel())
    lr = rg.linear_response(p, m, eigen=False, thesis=False)
    assert abs(r.G - lr["G_direct"]) <= 1e-13 * abs(lr["G_direct"])
    assert np.abs(r.u - lr["u_direct"]).max() <= 1e-12 * np.abs(lr["u_direct"]).max()
    assert r.residual < 1e-12


@pytest.mark.parametrize("matrix", ["hessian", "jacobian"])
def test_rigidity_ch4_reading_equals_dense_solve(state, matrix):
    """rigidity(stress="sym") = G_A + s . u with u from a dense solve of the pinned system.
    The condition number of the pinned block is ~1e3 here, so the two solves agree to
    ~1e3 eps relative; we allow 1e-11."""
    _, m, p = state
    r = rg.rigidity(p, m, matrix=matrix, stress="sym")
    dofs = r.dofs
    pin, keep = rg._pinned(dofs)
    Ms = r.M[dofs][:, dofs].toarray()
    b = mx.affine_force_derivative(p, m, matrix=matrix)[dofs]
    u = np.zeros(3 * p.n)
    u[dofs[keep]] = np.linalg.solve(Ms[np.ix_(keep, keep)], b[keep])
    g = r.G_A + mx.stress_gradient(p, m, stress="sym", matrix=matrix) @ u
    assert abs(r.G - g) <= 1e-11 * abs(g)
    if matrix == "hessian":
        ge = rg.rigidity(p, m, matrix="hessian", stress="sym", method="eig")
        assert abs(ge.G - g) <= 1e-11 * abs(g)
