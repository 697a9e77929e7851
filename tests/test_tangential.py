"""Tangential spring with history (Eqs. 3.8-3.9, 4.9-4.10) on two disks.

Kernel rule per evaluation: xi_T <- xi_T + P dr + u (dl_i + dl_j), then xi_T <- P xi_T when the
model projects (P = 1 - n n, n the current normal, u = (n^y, -n^x)); f_T = -k_T xi_T (linear)
or -k_T xi_N^{1/2} xi_T (Hertz-scaled).

Findings asserted here (properties of the thesis's force law, not of the code):

* Rigid rotation: with torque arms d_i/2 (Eq. 3.5 and v_T of Eq. 4.10) a rigid rotation by
  dtheta adds u (d_i/2 + d_j/2 - r) dtheta = xi_N dtheta u to xi_T: |f_T| is unchanged by the
  rotation itself only up to k_T xi_N Theta.  With the projection the history turns with the
  pair (up to the O(dtheta) shrink cos(dtheta)^M); without it xi_T stays fixed in the lab
  frame and turns out of the tangent plane: its normal part grows as |xi_T| sin(Theta).
* Closed cycles: only the linear spring WITH projection is passive (no energy gain in the limit
  of small steps).  The Hertz-scaled spring gains k_T s^2 (xi_hi^{1/2} - xi_lo^{1/2}) / 2 on the
  cycle load-at-low-overlap / press / unload / release, and the unprojected linear spring gains
  O(rho^3) on some loops of size rho.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from thesis_repro import ContactModel
from thesis_repro.kernel.integrate import evaluate_forces

from kernel_helpers import EPS, make_packing

D = (1.0, 1 / 1.4)
DSUM = 0.5 * (D[0] + D[1])
PHI_N = 0.4                      # direction of n = r_01 / |r_01|


def _pair(xn, xi=None):
    """Grain 0 at r_1 + (DSUM - xn) n, grain 1 at (2, 2); box L = 5 (no boundary involved)."""
    n = np.array([math.cos(PHI_N), math.sin(PHI_N)])
    q1 = np.array([2.0, 2.0])
    q0 = q1 + (DSUM - xn) * n
    p = make_packing([[*q0, 0.0], [*q1, 0.0]], D, 5.0)
    p.ensure_contacts()
    if xi is not None:
        p.contacts.xi[0] = xi
        p.contacts.touch[0] = 1
    return p


def _normal(p):
    r = p.q[0, :2] - p.q[1, :2]
    rr = np.hypot(*r)
    n = r / rr
    return n, np.array([n[1], -n[0]]), DSUM - rr


def _move(p, model, dq0=None, dq1=None):
    """Apply displacements to grains 0/1 and evaluate with update=True (dq = the step)."""
    dq = np.zeros((2, 3))
    if dq0 is not None:
        dq[0] = dq0
    if dq1 is not None:
        dq[1] = dq1
    p.q += dq
    return evaluate_forces(p, model, update=True, dq=dq)


MODELS_TL = [("hooke", "linear"), ("hertz", "hertz")]


@pytest.mark.parametrize("normal,tang", MODELS_TL)
@pytest.mark.parametrize("projection", [True, False])
def test_loading_unloading_by_rotation(normal, tang, projection):
    """Rotating grain 0 keeps n fixed: xi_T = u * (sum of dl) exactly; unloading returns 0."""
    model = ContactModel(normal=normal, kt=0.8, tangential=tang, projection=projection)
    xn = 0.02
    p = _pair(xn)
    evaluate_forces(p, model, update=True)
    n, u, _ = _normal(p)
    M, s = 100, 3e-3
    h = s / M
    for k in range(1, M + 1):
        F, _ = _move(p, model, dq0=[0, 0, h])
        xi_expected = u * (k * h)
        # sum of k equal doubles: relative round-off <= k eps
        np.testing.assert_allclose(p.contacts.xi[0], xi_expected, rtol=0, atol=2 * k * EPS * s)
    kte = 0.8 * (math.sqrt(xn) if tang == "hertz" else 1.0)
    fn = xn**1.5 if normal == "hertz" else xn
    fT = -kte * p.contacts.xi[0]
    # xi_N = DSUM - r carries the absolute round-off of r ~ 1 d, i.e. relative ~ eps / xi_N
    rt = 16 * EPS / xn
    np.testing.assert_allclose(F[0, :2], fn * n + fT, rtol=rt)
    np.testing.assert_allclose(F[1, :2], -(fn * n + fT), rtol=rt)
    # F~^l = f_T . u on both grains (Eq. 3.5)
    assert F[0, 2] == F[1, 2]
    assert F[0, 2] == pytest.approx(float(fT @ u), rel=rt)
    for _ in range(M):
        F, _ = _move(p, model, dq0=[0, 0, -h])
    # back to zero up to the round-off of 2M additions of h
    assert np.abs(p.contacts.xi[0]).max() <= 4 * M * EPS * s
    assert abs(F[0, 2]) <= 4 * M * EPS * s * kte


@pytest.mark.parametrize("projection", [True, False])
def test_loading_unloading_by_tangential_translation(projection):
    """Sliding grain 0 along u by s and back turns n by ~ s/r: xi_T returns to zero up to
    |P(n_M) - P(n_0)| h <= 2 (s/r) h for the unprojected rule (telescoping sum), and the same
    order with the projection."""
    model = ContactModel(normal="hooke", kt=1.0, projection=projection)
    xn = 0.02
    p = _pair(xn)
    evaluate_forces(p, model, update=True)
    n, u, _ = _normal(p)
    M, s = 200, 4e-3
    h = s / M
    for _ in range(M):
        F, _ = _move(p, model, dq0=[*(h * u), 0])
    # loaded: |xi_T| = s up to the turn of n (relative O((s/r)^2))
    r = DSUM - xn
    assert abs(np.hypot(*p.contacts.xi[0]) - s) <= s * (s / r) ** 2
    for _ in range(M):
        F, _ = _move(p, model, dq0=[*(-h * u), 0])
    bound = 2 * (s / r) * h
    assert np.hypot(*p.contacts.xi[0]) <= 2 * bound, (p.contacts.xi[0], bound)


def _rotate_pair(p, model, theta, M):
    """Rigid rotation of the pair about its midpoint by theta in M steps, l_i += d_i dtheta/2."""
    dth = theta / M
    c, s = math.cos(dth), math.sin(dth)
    R = np.array([[c, -s], [s, c]])
    for _ in range(M):
        mid = 0.5 * (p.q[0, :2] + p.q[1, :2])
        new = (p.q[:, :2] - mid) @ R.T + mid
        dq = np.zeros((2, 3))
        dq[:, :2] = new - p.q[:, :2]
        dq[:, 2] = p.diam * dth / 2
        p.q += dq
        F, _ = evaluate_forces(p, model, update=True, dq=dq)
    return F


@pytest.mark.parametrize("normal,tang", MODELS_TL)
@pytest.mark.parametrize("xn", [1e-4, 2e-2])
def test_objectivity_under_rigid_rotation(normal, tang, xn):
    theta, M = 0.6, 600
    dth = theta / M
    a = 0.01
    kt = 1.0
    kte = kt * (math.sqrt(xn) if tang == "hertz" else 1.0)
    r = DSUM - xn
    res = {}
    for projection in (True, False):
        model = ContactModel(normal=normal, kt=kt, tangential=tang, projection=projection)
        n0 = np.array([math.cos(PHI_N), math.sin(PHI_N)])
        u0 = np.array([n0[1], -n0[0]])
        p = _pair(xn, xi=a * u0)
        fT0 = kte * a
        F = _rotate_pair(p, model, theta, M)
        n, u, xn_now = _normal(p)
        assert xn_now == pytest.approx(xn, abs=1e-13)      # rigid: overlap unchanged
        xi = p.contacts.xi[0]
        # by hand: per step the kernel adds u_new (DSUM dth - r sin dth) and, with the
        # projection, first shrinks the old xi_T by u_old . u_new = cos dth
        inc = DSUM * dth - r * math.sin(dth)
        if projection:
            xu = a
            for _ in range(M):
                xu = math.cos(dth) * xu + inc
            np.testing.assert_allclose(xi, xu * u, rtol=1e-12, atol=1e-15)
        else:
            ref = a * u0.copy()
            ang = PHI_N
            for _ in range(M):
                ang += dth
                ref += inc * np.array([math.sin(ang), -math.cos(ang)])
            np.testing.assert_allclose(xi, ref, rtol=1e-12, atol=1e-15)
        fT = np.hypot(*xi) * kte
        res[projection] = (fT, abs(xi @ n) * kte, abs(xi @ u) * kte)
    # projection on: |f_T| changes only by the overlap term k_T xi_N Theta of the d_i/2 arms
    # plus the projection's O(dtheta) shrink a Theta dtheta / 2 (cos^M), no normal part
    fT, fnorm, ftan = res[True]
    assert abs(fT - fT0) <= kte * (xn * theta + a * theta * dth), (fT, fT0)
    assert fnorm <= 1e-15
    # projection off: xi_T frozen in the lab frame (same |f_T| up to the overlap term) but
    # turned out of the tangent plane: normal part |f_T| sin(Theta), tangential cos(Theta)
    fT, fnorm, ftan = res[False]
    assert abs(fT - fT0) <= kte * xn * theta * 1.01
    assert fnorm == pytest.approx(fT0 * math.sin(theta), abs=kte * xn * theta)
    assert ftan == pytest.approx(fT0 * math.cos(theta), abs=kte * xn * theta)


def _loop_work(model, path, xn=0.02):
    """Work done ON the pair, -sum (F_k + F_{k+1})/2 . dq, when grain 0 follows ``path``
    (M+1, 3) from xi_T = 0; and the energy change U_end - U_start."""
    p = _pair(xn)
    F0, o0 = evaluate_forces(p, model, update=True)
    W = 0.0
    for k in range(1, len(path)):
        dq0 = path[k] - path[k - 1]
        F1, o1 = _move(p, model, dq0=dq0)
        W -= 0.5 * float((F0[0] + F1[0]) @ dq0)
        F0 = F1
    return W, o1["energy"] - o0["energy"]


def _ellipse(rho, M, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=3)
    b = rng.normal(size=3)
    a /= np.linalg.norm(a)
    b /= np.linalg.norm(b)
    t = np.linspace(0, 2 * np.pi, M + 1)
    return rho * (np.outer(np.cos(t) - 1, a) + np.outer(np.sin(t), b))


@pytest.mark.parametrize("seed", [1, 3, 4])
def test_linear_projected_spring_has_no_energy_gain_over_closed_loops(seed):
    """Linear spring + projection: dU = -F.dq - (projection loss) in the continuum, so the work
    on a closed loop W = U_end - U_start + loss >= 0.  The discrete rule (normal at the step's
    end) leaves a defect W - dU of either sign that is first order in the step h = 2 pi rho / M
    (O(h^2) per step); Richardson-extrapolated to h -> 0 the work is >= 0 and equals dU >= 0."""
    model = ContactModel(normal="hooke", kt=1.0, tangential="linear", projection=True)
    rho = 4e-3
    W1, dU1 = _loop_work(model, _ellipse(rho, 1000, seed))
    W2, dU2 = _loop_work(model, _ellipse(rho, 4000, seed))
    assert dU1 >= 0 and dU2 >= 0          # closed loop: only 1/2 k_T |xi_T|^2 >= 0 remains
    d1, d2 = W1 - dU1, W2 - dU2
    # first order in the step: 4x the steps -> defect / 4, up to the next order O(1/M)
    assert d2 == pytest.approx(d1 / 4, rel=0.05), (d1, d2)
    W_inf = (4 * W2 - W1) / 3
    dU_inf = (4 * dU2 - dU1) / 3
    # extrapolation error: the next order of the defect, O(d2 / M) ~ |d2| * 1e-2 at most
    assert W_inf >= -abs(d2) * 0.05, (W_inf, d1, d2)
    assert W_inf == pytest.approx(dU_inf, abs=abs(d2) * 0.05 + 1e-20)


def test_hertz_scaled_spring_gains_energy_on_a_press_cycle():
    """Finding on Eq. 3.8: f_T = -k_T xi_N^{1/2} xi_T has no potential (f_N lacks the
    xi_N-derivative of k_T xi_N^{1/2} |xi_T|^2 / 2).  Cycle: load by rotation s at overlap
    xi_lo, press to xi_hi, unload by rotation, release.  Work on the pair: normal legs cancel
    (Hertz normal force is conservative, f_T is perpendicular to the normal legs), rotation legs
    give k_T s^2 (xi_lo^{1/2} - xi_hi^{1/2}) / 2 < 0: an energy GAIN.  The trapezoid rule is
    exact for the linear-in-xi_T rotation legs; the normal legs carry O(h^2) error."""
    kt, s, lo, hi, M = 1.0, 5e-3, 0.01, 0.03, 400
    for projection in (True, False):
        model = ContactModel(normal="hertz", kt=kt, projection=projection)
        n = np.array([math.cos(PHI_N), math.sin(PHI_N)])
        legs = [np.linspace([0, 0, 0], [0, 0, s], M + 1),
                np.linspace([0, 0, s], [*(-(hi - lo) * n), s], M + 1),
                np.linspace([*(-(hi - lo) * n), s], [*(-(hi - lo) * n), 0], M + 1),
                np.linspace([*(-(hi - lo) * n), 0], [0, 0, 0], M + 1)]
        path = np.concatenate([legs[0]] + [leg[1:] for leg in legs[1:]])
        W, dU = _loop_work(model, path, xn=lo)
        expected = 0.5 * kt * s**2 * (math.sqrt(lo) - math.sqrt(hi))
        # normal-leg trapezoid error: (hi-lo)^3 / M^2 * max|f_N''| / 12 ~ 1e-16; round-off 1e-18
        assert W == pytest.approx(expected, rel=1e-6, abs=1e-15), (W, expected)
        assert W < 0 and abs(dU) <= 1e-15


def test_unprojected_linear_spring_can_gain_energy_on_a_loop():
    """Finding: without the projection the defect -k_T (xi_T . n)(n . dr) of the work identity
    (see test_forces) makes some closed loops return more work than they took, |W| ~ rho^3,
    independent of the step; the projected rule on the same loop takes work (W >= 0 up to its
    O(step) defect, bounded here by the same loop at 4x the steps)."""
    seed = 4      # a loop with W < 0 (seeds 0-11 scanned: 4, 9, 11 give W < 0)
    Ws = []
    for rho in (2e-3, 4e-3):
        model = ContactModel(normal="hooke", kt=1.0, tangential="linear", projection=False)
        W, dU = _loop_work(model, _ellipse(rho, 2000, seed))
        Wf, _ = _loop_work(model, _ellipse(rho, 8000, seed))
        # step independent: relative change O(1/M)
        assert Wf == pytest.approx(W, rel=0.01)
        Ws.append(W)
    assert Ws[0] < 0 and Ws[1] < 0
    # third order in the loop size (next order relative O(rho / r) ~ 1e-2)
    assert Ws[1] / Ws[0] == pytest.approx(8.0, rel=0.05)
    model = ContactModel(normal="hooke", kt=1.0, tangential="linear", projection=True)
    Wp, dUp = _loop_work(model, _ellipse(4e-3, 8000, seed))
    assert Wp > 0 and Wp == pytest.approx(dUp, rel=0.01)


@pytest.mark.parametrize("damping", ["none", "contact"])
def test_coulomb_slip_caps_tangential_force(damping):
    """|f_T| <= mu |f_N| (Eq. 2.13; with dashpots |f_N| includes -eta v_N and f_T the
    tangential dashpot).  Once sliding, |f_T| = mu |f_N|; on reversal the spring unloads at once
    with stiffness k_T (Cundall-Strack rescaling of xi_T)."""
    mu, kt, xn = 0.3, 1.0, 0.02
    eta = 0.5 if damping == "contact" else 0.0
    model = ContactModel(normal="hooke", kt=kt, mu=mu, damping=damping, eta=eta)
    p = _pair(xn)
    n, u, _ = _normal(p)
    rng = np.random.default_rng(2)
    p.v[:] = rng.normal(0, 0.01, (2, 3)) if damping == "contact" else 0.0
    evaluate_forces(p, model, update=True)
    h = 1e-4
    slid = False
    for k in range(200):                 # k_T s = 2e-2 >> mu f_N = 6e-3: slip after ~60 steps
        F, _ = _move(p, model, dq0=[0, 0, h])
        vn = float((p.v[0, :2] - p.v[1, :2]) @ n)
        fN = abs(xn - eta * vn)           # overlap is fixed by a pure rotation
        # xi_N = DSUM - r has absolute round-off ~ eps (r ~ 1 d): tolerance 16 eps k_N d
        tolf = 16 * EPS
        fvec = F[0, :2]
        fT = fvec - (fvec @ n) * n
        assert np.hypot(*fT) <= mu * fN + tolf
        if np.hypot(*fT) >= mu * fN - tolf:
            slid = True
    assert slid, "the load never reached the Coulomb cap"
    if damping == "none":
        xi_slip = p.contacts.xi[0].copy()
        assert kt * np.hypot(*xi_slip) == pytest.approx(mu * xn, abs=tolf)
        F, _ = _move(p, model, dq0=[0, 0, -h])
        # reversal: elastic unloading by k_T h immediately
        assert abs(F[0, 2]) == pytest.approx(mu * xn - kt * h, abs=tolf)


def test_history_resets_when_contact_opens():
    model = ContactModel(normal="hertz", kt=1.0)
    p = _pair(0.01)
    evaluate_forces(p, model, update=True)
    n, u, _ = _normal(p)
    for _ in range(10):
        _move(p, model, dq0=[0, 0, 1e-3])
    assert p.contacts.touch[0] == 1 and np.hypot(*p.contacts.xi[0]) > 9e-3
    # open the contact (gap 0.01), stay inside the neighbor skin
    _move(p, model, dq0=[*(0.02 * n), 0])
    assert p.contacts.touch[0] == 0 and np.all(p.contacts.xi[0] == 0)
    # close it again with a pure normal move: the new contact starts with xi_T = 0
    F, obs = _move(p, model, dq0=[*(-0.02 * n), 0])
    assert obs["contacts"] == 1 and p.contacts.touch[0] == 1
    np.testing.assert_allclose(p.contacts.xi[0], 0.0, atol=1e-15)
    assert abs(F[0, 2]) <= 1e-15
