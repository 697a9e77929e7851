"""Lees–Edwards geometry: contacts across the sheared boundary, explicit images, the cell list,
and the image velocity gamma_dot L in dashpots and in the tangential history.

The image of j used for a pair is r_j + k (gamma L, L) (k = boxes crossed in y), moving with
velocity v_j + k (gamma_dot L, 0).  Every test builds the same physical contact a second way —
explicit image coordinates inside the box, or by hand in numpy — and compares.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro import ContactModel
from thesis_repro.kernel.geometry import pair_separation
from thesis_repro.kernel.integrate import evaluate_forces

from kernel_helpers import EPS, make_packing, random_state

GAMMAS = [0.3, 3.7, -3.7, -0.45, 12.25]
FRICTIONAL = ContactModel(normal="hertz", kt=1.0, damping="contact", eta=1.0)
L_BOX = 4.0


def _crossing_pair(gamma, k, *, v=None, xi=(0.013, -0.004)):
    """Two grains whose contact crosses the top (k = +1) or bottom (k = -1) boundary, and the
    same contact built from explicit image coordinates inside the box (no crossing)."""
    L = L_BOX
    off = gamma * L
    d = [1.0, 1 / 1.4]
    rij = np.array([-0.31, -0.52 * k])           # r_i - r_j(image): |r| = 0.605 < 0.857
    yi = 3.8 if k == 1 else 0.2
    ri = np.array([1.1, yi])
    rj_img = ri - rij                                # lies outside the box in y
    rj = rj_img - k * np.array([off, L])             # the grain itself, inside in y
    rj[0] -= L * math.floor(rj[0] / L)               # and folded in x (any multiple of L)
    v = np.zeros((2, 3)) if v is None else np.array(v, float)
    cross = make_packing([[*ri, 0.02], [*rj, -0.03]], d, L, gamma, v=v)
    # reference: both grains shifted into the box interior by the same vector, gamma-free
    shift = np.array([0.0, -1.5 * k])
    vref = v.copy()
    ref = make_packing([[*(ri + shift), 0.02], [*(rj_img + shift), -0.03]], d, L, 0.0, v=vref)
    for p in (cross, ref):
        p.ensure_contacts()
        assert p.contacts.pi.shape[0] == 1
        p.contacts.xi[0] = xi
        p.contacts.touch[0] = 1
    rx, ry, kk = pair_separation(cross.q, np.array([0]), np.array([1]), L, gamma)
    assert kk[0] == k and np.allclose([rx[0], ry[0]], rij, atol=1e-12)
    return cross, ref


@pytest.mark.parametrize("gamma,k", list(itertools.product(GAMMAS, (1, -1))))
def test_contact_across_sheared_boundary_equals_explicit_image(gamma, k):
    rng = np.random.default_rng(1)
    v = rng.normal(0, 0.2, (2, 3))
    gdot = 0.37
    cross, ref = _crossing_pair(gamma, k, v=v)
    # the image of j moves with v_j + k gamma_dot L: give the reference grain that velocity
    ref.v[1, 0] += k * gdot * L_BOX
    dq = rng.normal(0, 1e-3, (2, 3))
    dq_ref = dq.copy()
    doff = 2.1e-3                                     # offset increment since last evaluation
    dq_ref[1, 0] += k * doff
    Fc, oc = evaluate_forces(cross, FRICTIONAL, gamma_dot=gdot, dq=dq, doffset=doff,
                             update=True)
    Fr, orf = evaluate_forces(ref, FRICTIONAL, dq=dq_ref, update=True)
    assert oc["contacts"] == 1
    # coordinates differ by up to (|gamma| + 2) L ~ 60 d, so separations carry an absolute
    # round-off ~ 60 eps; forces are O(1) functions with O(1) derivatives of the separation
    tol = 64 * (abs(gamma) + 2) * L_BOX * EPS
    np.testing.assert_allclose(Fc, Fr, rtol=0, atol=tol)
    np.testing.assert_allclose(cross.contacts.xi, ref.contacts.xi, rtol=0, atol=tol)
    assert abs(oc["energy"] - orf["energy"]) <= tol
    # the test is sensitive to the image velocity: without it the dashpot force differs by
    # eta gamma_dot L ~ 1.5 (k_N units), far above tol
    Fwrong, _ = evaluate_forces(cross, FRICTIONAL, gamma_dot=0.0)
    assert np.abs(Fwrong - Fr).max() > 0.1


def _forces_by_hand(p, kn=1.0):
    """Frictionless Hertz forces summed over explicitly enumerated images (no minimum image):
    the image of j at r_j + b (gamma L, L) + a (L, 0), for the three b nearest in y and, for
    each b, the three a nearest in x (every image that can touch when L > 2 d_max)."""
    n, L, off = p.n, p.L, p.offset
    F = np.zeros((n, 2))
    x, y = p.q[:, 0], p.q[:, 1]
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            kb = round((y[i] - y[j]) / L)
            for b in (kb - 1, kb, kb + 1):
                ka = round((x[i] - x[j] - b * off) / L)
                for a in (ka - 1, ka, ka + 1):
                    rx = x[i] - (x[j] + b * off + a * L)
                    ry = y[i] - (y[j] + b * L)
                    r = math.hypot(rx, ry)
                    xn = 0.5 * (p.diam[i] + p.diam[j]) - r
                    if xn > 0:
                        f = kn * xn**1.5
                        F[i, 0] += f * rx / r
                        F[i, 1] += f * ry / r
    return F


@pytest.mark.parametrize("gamma", [0.0, 0.3, -0.77, 3.7, -3.7, 41.3])
def test_minimum_image_forces_equal_explicit_image_sum(gamma):
    p = random_state(n=24, phi=0.8, seed=8, gamma=gamma)
    F, obs = evaluate_forces(p, ContactModel(normal="hertz", kt=0.0))
    ref = _forces_by_hand(p)
    assert obs["contacts"] > 10
    # explicit image coordinates reach |gamma| L + 2 L ~ 200 d: absolute round-off in each
    # separation ~ eps * 200, forces Lipschitz with constant ~ 1.5 xi^{1/2} <= 1.5
    tol = 16 * (abs(gamma) + 3) * p.L * EPS
    np.testing.assert_allclose(F[:, :2], ref, rtol=0, atol=tol)


def _brute_pairs(q, diam, L, gamma, cut_extra):
    n = q.shape[0]
    i, j = np.triu_indices(n, 1)
    rx, ry, _ = pair_separation(q, i, j, L, gamma)
    keep = rx**2 + ry**2 < (0.5 * (diam[i] + diam[j]) + cut_extra) ** 2
    return set(zip(i[keep].tolist(), j[keep].tolist()))


@pytest.mark.parametrize("n", [16, 1024])
@pytest.mark.parametrize("gamma", [0.0, 0.3, -0.77, 3.7, 41.3])
def test_cell_list_pairs_equal_brute_force_minimum_image(n, gamma):
    rng = np.random.default_rng(n + 7)
    p = tr.new_packing(n, 0.85, rng=rng)
    p.gamma = gamma
    # unwrap arbitrarily: move grains by random whole Lees-Edwards images (same physics)
    b = rng.integers(-3, 4, n)
    a = rng.integers(-3, 4, n)
    p.q[:, 0] += b * p.offset + a * p.L
    p.q[:, 1] += b * p.L
    c = p.contacts
    c.rebuild(p.q, p.diam, p.L, p.gamma)
    dmax = p.diam.max()
    nc = int(math.floor(p.L / (dmax + c.skin_used)))
    # N = 16 exercises the all-pairs branch (fewer than 3 cells), N = 1024 the cell branch
    assert (nc < 3) == (n == 16)
    got = set(zip(c.pi.tolist(), c.pj.tolist()))
    assert len(got) == c.pi.shape[0], "duplicate pairs"
    assert np.all(c.pi < c.pj) and np.all(np.diff(c.pi * n + c.pj) > 0), "not sorted / i<j"
    ref = _brute_pairs(p.q, p.diam, p.L, p.gamma, c.skin_used)
    assert got == ref, (len(got - ref), len(ref - got))


def test_velocity_verlet_uses_image_velocity_across_sheared_boundary():
    """A dashpot + tangential-spring pair across the boundary, integrated with
    velocity_verlet(..., gamma_dot), follows the same relative motion as the pair placed inside
    the box with j's velocity shifted by k gamma_dot L (fixed gamma there)."""
    gdot = 0.05        # image speed gamma_dot L = 0.2 d/t0: the contact stays closed for t = 0.6
    k = 1
    rng = np.random.default_rng(4)
    v = rng.normal(0, 0.05, (2, 3))
    cross, ref = _crossing_pair(0.3, k, v=v)
    ref.v[1, 0] += k * gdot * L_BOX
    dt, nsteps = 0.01, 60
    tc = tr.velocity_verlet(cross, FRICTIONAL, dt, nsteps, gamma_dot=gdot, record_every=1)
    tref = tr.velocity_verlet(ref, FRICTIONAL, dt, nsteps, record_every=1)
    # relative coordinates through the minimum image vs the explicit pair
    for s in range(nsteps):
        qc, vc = tc[s, 0], tc[s, 1]
        qr, vr = tref[s, 0], tref[s, 1]
        g = 0.3 + gdot * dt * (s + 1)
        rx, ry, kk = pair_separation(qc, np.array([0]), np.array([1]), L_BOX, g)
        # the separation stays 1e-1 away from the box edge, so the image index is fixed
        assert kk[0] == k
        # round-off of O(1) coordinates, amplified at most ~ e^{t omega_max} ~ e^{0.6 * 2}
        # over t = 0.6: 1e-13 is generous
        np.testing.assert_allclose([rx[0], ry[0]], qr[0, :2] - qr[1, :2], atol=1e-13)
        np.testing.assert_allclose(qc[:, 2], qr[:, 2], atol=1e-13)
        np.testing.assert_allclose(vc[0], vr[0], atol=1e-13)
        np.testing.assert_allclose(vc[1] + [k * gdot * L_BOX, 0, 0], vr[1], atol=1e-13)
    assert cross.gamma == pytest.approx(0.3 + gdot * dt * nsteps, abs=1e-15)
    assert cross.contacts.touch.sum() == ref.contacts.touch.sum() == 1
    np.testing.assert_allclose(cross.contacts.touching()[2], ref.contacts.touching()[2],
                               atol=1e-13)
    # the run did something: the contact is loaded by the shear of the images
    assert np.abs(cross.contacts.xi - [0.013, -0.004]).max() > 1e-2


def test_image_separation_exact_is_rounded_once():
    """Pairs across the sheared boundary of a wide box (L = 120 d): the error-free separation is
    within 1 ulp of |r| of the exact rational value, while the plain sequence errs by up to
    ulp(L)/2 (the bound the Err diagnostic of App. F relies on)."""
    from fractions import Fraction
    from thesis_repro.kernel.geometry import image_separation_exact
    rng = np.random.default_rng(5)
    L, gamma = 120.0, 0.37
    off = gamma * L
    n = 400
    q = np.zeros((n, 3))
    q[:, 0] = rng.uniform(0, L, n)
    q[:, 1] = rng.uniform(0, L, n)
    i = np.arange(0, n, 2)
    j = i + 1
    # put j next to i through the boundary: one box up in y and shifted by the LE offset
    q[j, 0] = q[i, 0] + off + rng.uniform(-0.5, 0.5, i.size) + L * rng.integers(-1, 2, i.size)
    q[j, 1] = q[i, 1] + L + rng.uniform(-0.5, 0.5, i.size)
    dy = q[i, 1] - q[j, 1]
    k = np.floor(dy / L + 0.5)
    rx_plain = q[i, 0] - q[j, 0] - k * off
    rx_plain = rx_plain - L * np.floor(rx_plain / L + 0.5)
    rx, ry = image_separation_exact(q, i, j, L, off, rx_plain)
    for p in range(i.size):
        kk = int(k[p])
        m = round((q[i[p], 0] - q[j[p], 0] - kk * off - rx_plain[p]) / L)
        ex = (Fraction(q[i[p], 0]) - Fraction(q[j[p], 0]) - kk * Fraction(off) - m * Fraction(L))
        ey = Fraction(q[i[p], 1]) - Fraction(q[j[p], 1]) - kk * Fraction(L)
        assert abs(Fraction(rx[p]) - ex) <= Fraction(np.spacing(abs(rx[p]) + abs(ry[p])))
        assert abs(Fraction(ry[p]) - ey) <= Fraction(np.spacing(abs(rx[p]) + abs(ry[p])))
