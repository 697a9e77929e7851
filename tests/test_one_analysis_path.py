"""The Hertz path (matrices + rigidity, Ch. 3) and the harmonic path (hessian + ch4, Ch. 4)
compute the same linear-response objects; this test pins that they agree to round-off on
sheared states with tangential history (xi_T != 0) where both apply: Hooke/linear with and
without the projection of Eq. (4.10), and Hertz normal with the linear tangential spring.

Tolerance: both paths evaluate the same formulas from the same stored state with a different
order of floating-point operations, so entries agree to a few ulp of the largest entry; we
allow 64 eps max|X| (the sums over <= 6 contacts of a grain and the minimum image add at most a
few roundings each).
"""
import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro import ch4, matrices as mx, rigidity as rg
from thesis_repro import hessian as hs

EPS = np.finfo(float).eps
RT = 64 * EPS       # see module docstring


@pytest.fixture(scope="module")
def base():
    """One frictionless FB packing (N = 64, phi = 0.90) that every contact law then shears."""
    return tr.prepare(64, [0.90], tr.ContactModel(normal="hertz"), seed=3, increment=1e-2,
                      tol_intermediate=1e-10, relax_method="fire")[0.9]


def _sheared(p0, model, gamma=0.005, step=1e-3):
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
}


@pytest.fixture(scope="module", params=sorted(MODELS))
def state(request, base):
    m = MODELS[request.param]
    p = _sheared(base, m)
    assert np.abs(p.contacts.xi).max() > 1e-6, "need tangential history"
    return request.param, m, p


def _rel(a, b):
    a = a.toarray() if hasattr(a, "toarray") else np.asarray(a)
    b = b.toarray() if hasattr(b, "toarray") else np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def test_jacobians_agree(state):
    _, m, p = state
    assert _rel(mx.jacobian(p, m), hs.harmonic_jacobian(p, m)) <= RT


def test_hessian_eq_4_20_is_history_free_jacobian_and_effective_hessian(state):
    _, m, p = state
    H = hs.hessian(p, m)
    assert _rel(mx.jacobian(p, m, history=False), H) <= RT
    assert _rel(mx.effective_hessian(p, m, "contact"), H) <= RT


def test_affine_force_derivatives_agree(state):
    _, m, p = state
    assert _rel(mx.affine_force_derivative(p, m),
                ch4.affine_force_derivative(p, m, matrix="jacobian")) <= RT


def test_stress_gradients_and_affine_rigidity_against_each_other(state):
    """sigma_xy (Eq. 3.16, Hertz path) and sigma_sym (Eq. 4.15, harmonic path) are different
    stresses; their gradients are related by s_sym = (s_xy + s_yx) / 2, and s_yx is the
    gradient of -(1/L^2) sum f^y r^x, i.e. the same contact matrices with x and y exchanged.
    Checked through the kernel's sigma_xy - sigma_sym = (sigma_xy - sigma_yx)/2: finite
    differences of that antisymmetric part (h = 1e-6, error ~ eps |sigma| / h ~ 1e-12) match
    the analytic difference of the two paths."""
    _, m, p = state
    sxy = mx.stress_gradient(p, m)
    ssym = ch4.stress_gradient(p, m, matrix="jacobian")
    h = 1e-6
    n = p.n
    fd = np.full(3 * n, np.nan)
    for c in range(0, 3 * n, 5):     # every 5th coordinate: all three kinds x, y, l
        vals = []
        for sg in (1.0, -1.0):
            dq = np.zeros((n, 3))
            dq.flat[c] = sg * h
            q = p.copy()
            q.q += dq
            _, obs = tr.evaluate_forces(q, m, v=np.zeros((n, 3)), dq=dq, update=False)
            vals.append(obs["sigma_xy"] - obs["sigma_sym"])
        fd[c] = (vals[0] - vals[1]) / (2 * h)
    ok = np.isfinite(fd)
    assert np.abs((sxy - ssym)[ok] - fd[ok]).max() <= 1e-8 * max(np.abs(sxy).max(), 1.0)


def test_nonaffine_solves_agree(state):
    """The Hertz path's pinned LU (rigidity.nonaffine_direct) and the harmonic path's
    (ch4.rigidity's solve) give the same G_NA = s . u for the same J, b, s: u differs only by
    a rigid translation (gauge), and s annihilates translations."""
    _, m, p = state
    g, parts = ch4.rigidity(p, m, matrix="jacobian", return_parts=True)
    J = mx.jacobian(p, m)
    b = mx.affine_force_derivative(p, m)
    s = ch4.stress_gradient(p, m, matrix="jacobian")
    dr = rg.nonaffine_direct(J, b, s)
    # condition number of the pinned block times eps bounds the solve's relative error; the
    # residuals of both are ~1e-15 here, G_NA agrees to 1e-10 relative
    assert abs(dr.G_NA - parts["g_NA"]) <= 1e-10 * abs(parts["g_NA"])
    du = dr.u - parts["dqdgamma"]
    for a in (0, 1):
        dd = du[a::3][np.abs(parts["dqdgamma"][a::3]) > 0]
        assert np.ptp(dd) <= 1e-9 * np.abs(parts["dqdgamma"]).max()
