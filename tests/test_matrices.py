"""Tests of thesis_repro.analysis.matrices: analytic Jacobian, affine derivatives, effective Hessian.

Every analytic derivative is compared with central differences of the force kernel itself
(``evaluate_forces`` with ``dq`` = the displacement and ``update=False``).

Finite-difference error budget (h = 1e-7, derived in ``fd.fd_error_bound``): truncation
h^2/6 |F'''| with |F'''| dominated by the Hertz law (3/8) k_N xi_N^{-3/2} (<= 2e5 for the
smallest overlap xi_N ~ 2e-4 of these packings, so ~3e-10 absolute), plus round-off
2 R / h with R ~ 8 eps sum|f| + eps L k (~1e-15, so ~2e-8 absolute at most); relative to
max|J| ~ 0.1-2 this is < 1e-7.  The tests assert (i) that the measured difference is below that
bound and (ii) that the bound itself is below 1e-6 max|J|, so the required relative agreement
1e-6 is a statement the finite differences can actually resolve.

The k_T-proportional part of J is hidden below the normal force's round-off when
k_T/k_N = 1e-8 (k_T xi_N^{1/2} ~ 1e-9 vs round-off ~1e-8), so it is checked separately with
k_N -> 1e-10 k_T (a model whose force is, to 1e-10, the tangential force alone).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp

import thesis_repro as tr
from thesis_repro.analysis import contacts as ct, fd, matrices as mx, printed
from thesis_repro.kernel.model import ContactModel
from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing

EPS = np.finfo(float).eps
H = 1e-7
KTS = (1e-8, 1e-4, 1e-2, 1.0, 10.0)
LAWS = [(nl, tl, pr) for nl in ("hertz", "hooke") for tl in ("hertz", "linear")
        for pr in (True, False)]
PREP = ContactModel(normal="hertz", kt=1e-2)          # no damping: relaxed by FIRE


# ----------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def fb32():
    """Hertz FB packing, N = 32, phi = 0.86 (prepared with a coarse increment 1e-2)."""
    return tr.prepare(32, [0.86], PREP, seed=1, increment=1e-2)[0.86]


@pytest.fixture(scope="module")
def fb16_hooke():
    """Hooke FB packing, N = 16, phi = 0.88."""
    return tr.prepare(16, [0.88], ContactModel(normal="hooke", kt=1.0), seed=3,
                      increment=1e-2)[0.88]


@pytest.fixture(scope="module")
def relaxed_history(fb32):
    """FB state after a step strain 1e-3 and FIRE relaxation: xi_T != 0, perpendicular to n."""
    p = fb32.copy()
    tr.step_strain(p, 1e-3)
    tr.relax(p, PREP, 1e-12, method="fire")
    return p


@pytest.fixture(scope="module")
def sheared(fb32):
    """gamma = 0.1 (step strain + FIRE): contacts across sheared Lees–Edwards images."""
    p = fb32.copy()
    tr.step_strain(p, 0.1)
    tr.relax(p, PREP, 1e-12, method="fire")
    return p


def random_history(p, seed, scale=1e-3, perpendicular=False):
    """Copy of p with random xi_T of size ~scale [d] on every touching pair."""
    q = p.copy()
    c = q.contacts
    rng = np.random.default_rng(seed)
    ca = mx.contact_geometry(q, PREP)
    key = c.pi * q.n + c.pj
    idx = np.searchsorted(key, ca.i * q.n + ca.j)
    xi = scale * rng.standard_normal((len(idx), 2))
    if perpendicular:
        xi = np.sum(xi * ca.u, axis=1)[:, None] * ca.u
    c.xi[idx] = xi
    c.touch[idx] = 1
    return q


def xi_state(name, fb32, relaxed_history):
    if name == "zero":
        q = fb32.copy()
        q.contacts.xi[:] = 0.0
        return q
    if name == "random":
        return random_history(fb32, 7)
    return relaxed_history


def model_of(nl, tl, pr, kt, kn=1.0):
    return ContactModel(normal=nl, tangential=tl, projection=pr, kt=kt, kn=kn)


def rel_err(J, Jf):
    J = J.toarray() if sp.issparse(J) else J
    return float(np.max(np.abs(J - Jf)) / np.max(np.abs(Jf)))


def check_fd(p, model, label=""):
    J = mx.jacobian(p, model).toarray()
    Jf = fd.jacobian_fd(p, model, h=H)
    err = float(np.max(np.abs(J - Jf)))
    scale = float(np.max(np.abs(J)))
    bound = fd.fd_error_bound(p, model, h=H)
    assert np.all(np.isfinite(J))
    # the FD bound must resolve the 1e-6 criterion, and the measured error must respect it
    assert bound < 1e-6 * scale, f"{label}: FD bound {bound:.2e} vs |J| {scale:.2e}"
    assert err <= bound, f"{label}: |J - J_fd| = {err:.3e} exceeds the FD bound {bound:.3e}"
    assert err < 1e-6 * scale, f"{label}: relative error {err / scale:.2e}"
    return J, Jf


# ------------------------------------------------------------------------- J versus FD of kernel
@pytest.mark.parametrize("state", ["zero", "random", "relaxed"])
@pytest.mark.parametrize("kt", KTS)
@pytest.mark.parametrize("nl,tl,pr", LAWS)
def test_jacobian_equals_fd(fb32, relaxed_history, state, kt, nl, tl, pr):
    """Analytic J = FD J of the kernel to < 1e-6 relative (both normal and tangential laws,
    projection on/off, xi_T = 0 / random / after a strain step)."""
    p = xi_state(state, fb32, relaxed_history)
    check_fd(p, model_of(nl, tl, pr, kt), f"{nl}/{tl}/proj={pr} kt={kt} xi={state}")


@pytest.mark.parametrize("state", ["zero", "random", "relaxed"])
@pytest.mark.parametrize("kt", KTS)
@pytest.mark.parametrize("tl,pr", [("hertz", True), ("hertz", False), ("linear", True),
                                   ("linear", False)])
def test_tangential_part_equals_fd(fb32, relaxed_history, state, kt, tl, pr):
    """The k_T part of J (incl. history terms) alone: k_N = 1e-10 k_T makes it the whole force,
    so FD resolves it to 1e-6 even for k_T/k_N = 1e-8."""
    p = xi_state(state, fb32, relaxed_history)
    check_fd(p, model_of("hertz", tl, pr, kt, kn=1e-10 * kt), f"tangential {tl} {pr} {kt}")


def test_jacobian_equals_fd_n64():
    """N = 64 Hertz FB packing with and without random history, the thesis model."""
    model = tr.thesis_hertz(1e-4)          # dashpots are ignored by J (q-dot = 0)
    p = tr.prepare(64, [0.86], PREP, seed=2, increment=1e-2)[0.86]
    assert p.n == 64
    check_fd(p, model, "N64 xi=0")
    check_fd(random_history(p, 3, perpendicular=True), model, "N64 xi random")


@pytest.mark.parametrize("kt", (1e-8, 1.0, 10.0))
def test_jacobian_equals_fd_hooke_packing(fb16_hooke, kt):
    """Harmonic model on its own FB packing (N = 16), with random history."""
    for pr in (True, False):
        m = model_of("hooke", "linear", pr, kt)
        check_fd(fb16_hooke, m, "hooke fb")
        check_fd(random_history(fb16_hooke, 11), m, "hooke fb xi")


def test_frictionless_jacobian(fb32):
    """k_T = 0: rotational rows and columns vanish; translational block = FD."""
    m = ContactModel(normal="hertz", kt=0.0)
    J, _ = check_fd(fb32, m, "frictionless")
    assert np.all(J[2::3] == 0) and np.all(J[:, 2::3] == 0)


def test_untouched_history_is_ignored(fb32):
    """A pair with touch = 0 has no live history: the kernel ignores its stored xi, so must J."""
    p = random_history(fb32, 5)
    p.contacts.touch[::2] = 0
    m = model_of("hertz", "hertz", True, 1.0)
    check_fd(p, m, "touch=0")
    q = p.copy()
    q.contacts.xi[q.contacts.touch == 0] = 0.0
    assert abs(mx.jacobian(p, m) - mx.jacobian(q, m)).max() == 0.0


def test_slip_model_without_sliding_is_unchanged(fb32):
    """A finite mu with no sliding contact gives the same J; a sliding one is refused."""
    p = random_history(fb32, 2)
    m = model_of("hertz", "hertz", True, 1.0)
    J = mx.jacobian(p, m)
    assert abs(J - mx.jacobian(p, m.with_(mu=1e6))).max() == 0.0
    with pytest.raises(ValueError, match="sliding"):
        mx.jacobian(p, m.with_(mu=1e-9))


# ------------------------------------------------------------------------ zero modes, symmetry
@pytest.mark.parametrize("state", ["zero", "random", "relaxed", "sheared"])
def test_C21_translational_zero_modes(fb32, relaxed_history, sheared, state):
    """C21 (App. A): J e_x = J e_y = 0, and e_x^T J = e_y^T J = 0 (Newton's third law)."""
    p = sheared if state == "sheared" else xi_state(state, fb32, relaxed_history)
    for kt in KTS:
        J = mx.jacobian(p, model_of("hertz", "hertz", True, kt)).toarray()
        n = p.n
        ex = np.tile([1.0, 0.0, 0.0], n)
        ey = np.tile([0.0, 1.0, 0.0], n)
        # each entry is a sum of <= 2 z (z <= 8) contact terms that cancel in pairs, each with
        # one rounding: |residual| <= 2 z eps max|J| (z = 8 -> 16 eps)
        tol = 16 * EPS * np.abs(J).max()
        for e in (ex, ey):
            assert np.abs(J @ e).max() <= tol
            assert np.abs(e @ J).max() <= tol


@pytest.mark.parametrize("kt", KTS)
def test_symmetric_without_history(fb32, kt):
    """xi_T = 0: J symmetric to round-off (the contact matrices K are symmetric)."""
    for nl, tl, pr in LAWS:
        J = mx.jacobian(fb32, model_of(nl, tl, pr, kt))
        assert mx.is_symmetric(J, rtol=1e-14), (nl, tl, pr)


@pytest.mark.parametrize("state", ["random", "relaxed"])
def test_asymmetry_is_exactly_history(fb32, relaxed_history, state):
    """With xi_T != 0, J - J^T equals H - H^T with H the history terms; the FD Jacobian of the
    kernel confirms it independently: J_fd(xi) - [H_fd] is symmetric within the FD error,
    where H_fd = J_fd(xi) - J_fd(xi = 0) at the same geometry."""
    p = xi_state(state, fb32, relaxed_history)
    p0 = p.copy()
    p0.contacts.xi[:] = 0.0
    m = model_of("hertz", "hertz", True, 1.0)
    J = mx.jacobian(p, m).toarray()
    Hh = mx.history_terms(p, m).toarray()
    assert not mx.is_symmetric(J, rtol=1e-8)
    assert mx.is_symmetric(J - Hh, rtol=1e-14)
    assert np.abs(Hh).max() > 0
    # H is linear in xi_T (H = J - J(xi=0) carries the round-off of J: a few eps max|J|)
    p2 = p.copy()
    p2.contacts.xi *= 2.0
    H2 = mx.history_terms(p2, m).toarray()
    assert np.abs(H2 - 2 * Hh).max() <= 8 * EPS * np.abs(J).max()
    # kernel-level statement
    Jf, J0f = fd.jacobian_fd(p, m), fd.jacobian_fd(p0, m)
    Hf = Jf - J0f
    bound = fd.fd_error_bound(p, m) + fd.fd_error_bound(p0, m)
    assert np.abs(Hf - Hh).max() <= bound
    assert np.abs((Jf - Hf) - (Jf - Hf).T).max() <= 2 * fd.fd_error_bound(p0, m)


def test_is_symmetric_helper():
    A = np.array([[1.0, 2.0], [2.0, 3.0]])
    assert mx.is_symmetric(A) and mx.is_symmetric(sp.csr_matrix(A))
    B = A.copy()
    B[0, 1] += 1e-9
    assert not mx.is_symmetric(B) and not mx.is_symmetric(sp.csr_matrix(B))
    assert mx.is_symmetric(B, rtol=1e-9)
    assert mx.is_symmetric(np.zeros((3, 3))) and mx.is_symmetric(sp.csr_matrix((3, 3)))
    with pytest.raises(ValueError):
        mx.is_symmetric(np.zeros((2, 3)))


# ------------------------------------------------------------------------- two disks, closed form
def two_disks(angle, xn, L=6.0, gamma=0.0, across=False):
    """Disks 0 (d = 1) and 1 (d = 1/1.4) with r_0 - r_1 = (1.2/1.4... - xn)(cos a, sin a)."""
    diam = np.array([1.0, 1.0 / 1.4])
    dsum = 0.5 * diam.sum()
    r = dsum - xn
    nvec = np.array([math.cos(angle), math.sin(angle)])
    q = np.zeros((2, 3))
    if across:
        q[0, :2] = [1.0, L - 0.3]
        img = q[0, :2] - r * nvec           # wanted image position of disk 1
        q[1, :2] = img - np.array([gamma * L, L])   # image of j is r_j + (offset, L)
    else:
        q[0, :2] = [3.0, 3.0]
        q[1, :2] = q[0, :2] - r * nvec
    q[0, 2], q[1, 2] = 0.013, -0.021
    mass = diam**2
    p = Packing(q, np.zeros((2, 3)), diam, mass, mass * diam**2 / 8, L, gamma, Contacts(0.3))
    p.ensure_contacts()
    return p


def closed_form_offdiag(nx, ny, r, xn, xi, kn, kt, hertz, tang_hertz, proj):
    """J_01 (force on 0, coordinates of 1) element by element: App. B corrected (module doc)."""
    sq = math.sqrt(xn)
    fn, dfn = (kn * xn * sq, 1.5 * kn * sq) if hertz else (kn * xn, kn)
    kte, ch = (kt * sq, 0.5 * kt / sq) if tang_hertz else (kt, 0.0)
    ux, uy = ny, -nx
    xin = xi[0] * nx + xi[1] * ny
    ex, ey = (xi[0] - xin * nx, xi[1] - xin * ny) if proj else (xi[0], xi[1])
    ue = ux * ex + uy * ey
    a = dfn + fn / r
    J = np.zeros((3, 3))
    J[0, 0] = fn / r - a * nx**2 - kte * ny**2 + ch * ex * nx              # B.25 + B.26 (corr.)
    J[0, 1] = -a * nx * ny + kte * nx * ny + ch * ex * ny                  # B.27 + B.28 (corr.)
    J[1, 0] = -a * nx * ny + kte * nx * ny + ch * ey * nx                  # B.31 + B.32 (corr.)
    J[1, 1] = fn / r - a * ny**2 - kte * nx**2 + ch * ey * ny              # B.33 + B.34
    if proj:   # rotation of the projection, absent from App. B
        J[0, 0] += kte * (nx * ex + xin * (1 - nx * nx)) / r
        J[0, 1] += kte * (nx * ey - xin * nx * ny) / r
        J[1, 0] += kte * (ny * ex - xin * nx * ny) / r
        J[1, 1] += kte * (ny * ey + xin * (1 - ny * ny)) / r
    J[0, 2] = kte * ny                                                     # B.30 (no history)
    J[1, 2] = -kte * nx                                                    # B.36 (no history)
    J[2, 0] = -kte * ny + ch * ue * nx + kte * xin * ux / r                # B.38 (+ history)
    J[2, 1] = kte * nx + ch * ue * ny + kte * xin * uy / r                 # B.40 (+ history)
    J[2, 2] = kte                                                          # B.42
    return J


@pytest.mark.parametrize("angle", [0.3, 1.9, -2.4])
@pytest.mark.parametrize("nl,tl,pr", LAWS)
@pytest.mark.parametrize("xi_kind", ["zero", "perp", "general"])
@pytest.mark.parametrize("across", [False, True])
def test_two_disk_blocks_closed_form(angle, nl, tl, pr, xi_kind, across):
    """The four 3x3 blocks of a two-disk contact equal the corrected App. B closed forms
    (diagonal blocks from A.3: J_00 = -J_01 on x, y columns, +J_01 on the l column;
    J_10 = D J_00, J_11 = D J_00 D with D = diag(-1, -1, 1)), also across a sheared image."""
    xn = 0.013
    p = two_disks(angle, xn, gamma=0.37 if across else 0.0, across=across)
    c = p.contacts
    assert len(c.pi) == 1
    nx, ny = math.cos(angle), math.sin(angle)
    xi = {"zero": np.zeros(2), "perp": 4e-3 * np.array([ny, -nx]),
          "general": np.array([3e-3, -5e-3])}[xi_kind]
    c.xi[0] = xi
    c.touch[0] = 1
    kt, kn = 0.7, 1.3
    m = model_of(nl, tl, pr, kt, kn=kn)
    ca = mx.contact_geometry(p, m)
    assert abs(ca.xn[0] - xn) < 1e-14 and (ca.k[0] != 0) == across
    J = mx.jacobian(p, m).toarray()
    r = 0.5 * (1 + 1 / 1.4) - xn
    J01 = closed_form_offdiag(nx, ny, r, xn, xi, kn, kt, nl == "hertz", tl == "hertz", pr)
    D = np.diag([-1.0, -1.0, 1.0])
    J00 = J01 @ D
    tol = 1e-14 * max(1.0, np.abs(J01).max())     # a few roundings of O(1) terms
    np.testing.assert_allclose(J[0:3, 3:6], J01, rtol=0, atol=tol)
    np.testing.assert_allclose(J[0:3, 0:3], J00, rtol=0, atol=tol)
    np.testing.assert_allclose(J[3:6, 0:3], D @ J00, rtol=0, atol=tol)
    np.testing.assert_allclose(J[3:6, 3:6], D @ J00 @ D, rtol=0, atol=tol)
    # and the kernel agrees
    Jf = fd.jacobian_fd(p, m)
    assert np.abs(J - Jf).max() <= fd.fd_error_bound(p, m)


def test_printed_B26_sign_is_wrong():
    """The printed first term of B.26 (+k_T xi_N^{1/2} (n^y)^2) contradicts the kernel; the
    corrected one (-) agrees with FD (SPEC §3)."""
    angle, xn = 0.8, 0.02
    p = two_disks(angle, xn)
    m = model_of("hertz", "hertz", True, 1.0)
    Jf = fd.jacobian_fd(p, m)
    r = 0.5 * (1 + 1 / 1.4) - xn
    nx, ny = math.cos(angle), math.sin(angle)
    normal = 1.0 * xn**1.5 / r - (1.5 + xn / r) * math.sqrt(xn) * nx**2       # B.25
    printed = normal + math.sqrt(xn) * ny**2
    corrected = normal - math.sqrt(xn) * ny**2
    err_c = abs(Jf[0, 3] - corrected)
    err_p = abs(Jf[0, 3] - printed)
    assert err_c < fd.fd_error_bound(p, m) and err_p > 1e3 * err_c


# ------------------------------------------------------------------------- Lees–Edwards
def test_lees_edwards_images(sheared):
    """gamma = 0.1: contacts across sheared images exist; J, b, s and G_A equal FD there."""
    m = model_of("hertz", "hertz", True, 1e-2)
    ca = mx.contact_geometry(sheared, m)
    assert sheared.gamma == pytest.approx(0.1) and np.sum(ca.k != 0) > 0
    check_fd(sheared, m, "sheared")
    b, bf = mx.affine_force_derivative(sheared, m), fd.affine_force_derivative_fd(sheared, m, h=H)
    assert np.abs(b - bf).max() < 1e-6 * np.abs(b).max()


# ------------------------------------------------------------------------- affine derivatives
@pytest.mark.parametrize("state", ["zero", "random", "relaxed"])
@pytest.mark.parametrize("nl,tl,pr", LAWS)
def test_affine_derivatives_fd(fb32, relaxed_history, state, nl, tl, pr):
    """b = dF~/dgamma (affine step, xi_T kept), s = dsigma/dq, G_A = dsigma/dgamma: analytic =
    FD of the kernel.  Tolerance 1e-6 relative: the affine step moves every r_ij by h r^y
    (|r^y| <= 1.2), so the FD error budget is that of the J test times 1.2."""
    p = xi_state(state, fb32, relaxed_history)
    m = model_of(nl, tl, pr, 1.0)
    b, bf = mx.affine_force_derivative(p, m), fd.affine_force_derivative_fd(p, m, h=H)
    assert np.abs(b - bf).max() < 1e-6 * np.abs(b).max()
    s, sf = mx.stress_gradient(p, m), fd.stress_gradient_fd(p, m, h=H)
    assert np.abs(s - sf).max() < 1e-6 * np.abs(s).max()
    ga, gaf = mx.affine_rigidity(p, m), fd.affine_rigidity_fd(p, m, h=H)
    assert abs(ga - gaf) < 1e-6 * abs(ga)
    # sigma_xy is a cancelling sum over the contacts, summed in a different order (and with
    # FMA) by the force kernel: the round-off bound is ~64 eps times the scale of its terms,
    # sum |f_ij| |r_ij| / L^2, which is at least the virial pressure (not |sigma_xy| itself)
    ca = mx.contact_geometry(p, m)
    scale = np.sum(np.abs(ca.f).sum(axis=1) * np.hypot(ca.rx, ca.ry)) / p.L**2
    sig = mx.shear_stress(p, m)
    assert abs(sig - tr.shear_stress(p, m)) <= 64 * np.finfo(float).eps * scale


def test_G_A_closed_form_at_zero_history(fb32):
    """xi_T = 0: G_A = (1/L^2) sum (r^y)^2 [f_N' (n^x)^2 - (f_N/r)(n^y)^2] (Eq. 3.42 with
    J_N of Eq. 3.27), positive for a compressed packing."""
    m = model_of("hertz", "hertz", True, 1.0)
    ca = mx.contact_geometry(fb32, m)
    ref = np.sum(ca.ry**2 * (ca.dfn * ca.n[:, 0]**2 - ca.fn / ca.r * ca.n[:, 1]**2)) / fb32.L**2
    ga = mx.affine_rigidity(fb32, m)
    assert ga > 0 and ga == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("state", ["zero", "relaxed"])
def test_linear_response_sign_convention(fb32, relaxed_history, state):
    """J u = b is the force balance after the step: with u = J^+ b dgamma the residual force
    after the affine step plus the displacement u (xi_T advanced by the kernel) is O(dgamma^2),
    and sigma changes by (G_A + s . u/dgamma) dgamma to O(dgamma^2)."""
    p = xi_state(state, fb32, relaxed_history)
    m = model_of("hertz", "hertz", True, 1e-2)
    J = mx.jacobian(p, m).toarray()
    b = mx.affine_force_derivative(p, m)
    dg = 1e-6
    u = np.linalg.lstsq(J, b, rcond=1e-12)[0]
    assert np.abs(J @ u - b).max() < 1e-8 * np.abs(b).max()      # b lies in the range of J
    q = p.copy()
    sig0 = tr.shear_stress(q, m)
    tr.step_strain(q, dg)
    F_aff, _ = tr.evaluate_forces(q, m, v=np.zeros((q.n, 3)))
    du = (u * dg).reshape(q.n, 3)
    q.q += du
    F_na, obs = tr.evaluate_forces(q, m, v=np.zeros((q.n, 3)), dq=du)
    # after the affine step alone the force is b dgamma (first order); adding u cancels it
    assert np.abs(F_aff.ravel() - b * dg).max() < 1e-3 * np.abs(b).max() * dg
    assert np.abs(F_na).max() < 1e-3 * np.abs(b).max() * dg
    G = mx.affine_rigidity(p, m) + mx.stress_gradient(p, m) @ u
    assert (obs["sigma_xy"] - sig0) / dg == pytest.approx(G, rel=1e-4)


# ------------------------------------------------------------------------- effective Hessian
@pytest.mark.parametrize("nl,tl,pr", LAWS)
def test_effective_hessian(fb32, relaxed_history, nl, tl, pr):
    """App. E (E.2): symmetric in both readings; 'contact' reading = J exactly when xi_T = 0
    (to a few roundings); with xi_T != 0 it equals J without the history terms; 'literal'
    equals 'contact' only for the Hooke/linear model."""
    m = model_of(nl, tl, pr, 1e-2)
    for p in (fb32, relaxed_history):
        Hc = mx.effective_hessian(p, m, "contact")
        Hl = mx.effective_hessian(p, m, "literal")
        assert mx.is_symmetric(Hc, rtol=1e-15) and mx.is_symmetric(Hl, rtol=1e-15)
        J0 = mx.jacobian(p, m, history=False)
        assert abs(Hc - J0).max() <= 8 * EPS * abs(J0).max()
    J = mx.jacobian(fb32, m)
    assert abs(mx.effective_hessian(fb32, m) - J).max() <= 8 * EPS * abs(J).max()
    diff = abs(Hl - Hc).max()
    if nl == "hooke" and tl == "linear":
        assert diff == 0.0
    else:
        assert diff > 1e-3 * abs(Hc).max()
    with pytest.raises(ValueError, match="stiffness"):
        mx.effective_hessian(fb32, m, "other")


# ------------------------------------------------------------------------- vanishing overlap
def test_vanishing_overlap_guard():
    """Contacts with xi_N -> 0: J stays finite; the xi_N^{-1/2} factor is capped at
    k_T / (2 xn_floor^{1/2}) (xn_floor = 64 eps max(L, 1), the resolution of xi_N); a pair at
    r >= (d_i + d_j)/2 is not a contact (J = 0), as in the kernel."""
    m = model_of("hertz", "hertz", True, 1.0)
    xi = np.array([2e-3, 1e-3])
    L = 6.0
    floor = ct.XN_FLOOR_ULPS * EPS * L
    seen_tiny = False
    for xn in [1e-6, 1e-10, 1e-13, 1e-15, 1e-16, 3e-17, 0.0, -1e-16]:
        p = two_disks(0.7, xn, L=L)
        p.contacts.xi[0] = xi
        p.contacts.touch[0] = 1
        ca = mx.contact_geometry(p, m)
        J = mx.jacobian(p, m).toarray()
        assert np.all(np.isfinite(J))
        if len(ca.r) == 0:
            assert np.all(J == 0)
            continue
        assert ca.ch[0] <= 0.5 * m.kt / math.sqrt(floor) * (1 + 1e-12)
        seen_tiny |= ca.xn[0] < floor
        # |J| <= normal (<= 3 sqrt(xn) + xn) + k_e (2 + |xi|/r) + c_h |xi| (2 entries)
        cap = 3 * math.sqrt(max(ca.xn[0], 0)) + 3 * ca.ke[0] + 2 * ca.ch[0] * np.hypot(*xi)
        assert np.abs(J).max() <= cap + 1e-12
    assert seen_tiny
    with pytest.raises(ValueError, match="xn_floor"):
        mx.jacobian(two_disks(0.7, 1e-3), m, xn_floor=0.0)


# ------------------------------------------------------------------------- argument checks
def test_bad_arguments(fb32):
    m = model_of("hertz", "hertz", True, 1.0)
    with pytest.raises(ValueError, match="model"):
        mx.jacobian(fb32, "hertz")
    for h in (0.0, -1e-7, float("nan"), "x"):
        with pytest.raises(ValueError, match="h"):
            fd.jacobian_fd(fb32, m, h=h)
    with pytest.raises(ValueError):
        fd.block_errors(np.zeros((3, 3)), np.zeros((6, 6)))


# ------------------------------------------------------------------------- printed App. B
def test_printed_appendix_b_at_zero_history(fb32):
    """At xi_T = 0 the printed App. B Jacobian differs from the kernel's only in the
    off-diagonal xx elements (B.26's first-term sign), by exactly 2 k_T xi_N^{1/2} (n^y)^2."""
    p = fb32.copy()
    p.contacts.xi[:] = 0.0
    m = model_of("hertz", "hertz", True, 1.0)
    Jp = printed.printed_jacobian(p, m).toarray()
    J = mx.jacobian(p, m).toarray()
    D = Jp - J
    ca = mx.contact_geometry(p, m)
    expect = np.zeros_like(D)
    val = 2.0 * ca.ke * ca.n[:, 1]**2
    expect[3 * ca.i, 3 * ca.j] = val
    expect[3 * ca.j, 3 * ca.i] = val
    # a few roundings of O(1) entries
    assert np.abs(D - expect).max() <= 16 * EPS * np.abs(J).max()
    with pytest.raises(ValueError, match="Hertz"):
        printed.printed_jacobian(p, model_of("hooke", "linear", True, 1.0))


def test_fd_warns_near_contact_switch():
    """jacobian_fd warns when a pair is within 4 h of opening (FD would straddle it)."""
    p = two_disks(0.4, 1e-8)
    with pytest.warns(RuntimeWarning, match="straddle"):
        fd.jacobian_fd(p, model_of("hertz", "hertz", True, 1.0))


@pytest.mark.parametrize("kt", [0.0, 1e-4, 1.0])
def test_linear_response_terms_equal_the_separate_functions(relaxed_history, kt):
    """The one-pass J, b, s, G_A (used by rigidity.derivatives) are the same arithmetic as
    jacobian or hessian / affine_force_derivative / stress_gradient / affine_rigidity, on a state
    with xi_T != 0: equal to round-off of the summation order (1e-14 relative)."""
    m = ContactModel(normal="hertz") if kt == 0 else tr.thesis_hertz(kt)
    p = relaxed_history
    for matrix in mx.MATRICES:
        for stress in mx.STRESSES:
            t = mx.linear_response_terms(p, m, matrix=matrix, stress=stress)
            M = mx.jacobian(p, m) if matrix == "jacobian" else mx.hessian(p, m)
            assert abs(t.M - M).max() <= 1e-14 * abs(M).max()
            kw = dict(matrix=matrix)
            for got, ref in ((t.b, mx.affine_force_derivative(p, m, **kw)),
                             (t.s, mx.stress_gradient(p, m, stress=stress, **kw))):
                assert np.abs(got - ref).max() <= 1e-14 * np.abs(ref).max(), (matrix, stress)
            GA = mx.affine_rigidity(p, m, stress=stress, **kw)
            assert abs(t.G_A - GA) <= 1e-14 * abs(GA)
