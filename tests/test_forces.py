"""Force kernel: Newton's third law, torque balance, F = -grad U, work identity of the history.

Conventions checked (SPEC §1, thesis Eqs. 3.4-3.9, 4.8-4.10): force on i from j is
f = f_N n + f_T with n = r_ij/|r_ij|; the generalized rotational force of a pair is
F~^l_i = F~^l_j = f_T . u, u = (n^y, -n^x) (Eq. 3.5 with T_ij = -(d_i/2) n x f).

A finding recorded here (not a bug of the code, a property of Eq. 3.5): with torque arms d_i/2
the angular momentum of a pair is NOT conserved when grains overlap:
    r_ij x f + T_ij + T_ji = (r - (d_i + d_j)/2) (n x f) = -xi_N (n x f_T).
The tests assert this exact identity (so the kernel is what the thesis writes), and the zero
total torque for frictionless models, where n x f = 0.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from thesis_repro import ContactModel
from thesis_repro.kernel.integrate import evaluate_forces

from kernel_helpers import (EPS, all_models, make_packing, model_id, pair_forces, random_state,
                            touching_mask)

MODELS = all_models()


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def _drag_free(F, p, model):
    """Pair part of F: add back the drag -eta M v, which is not a pair force (Eq. 4.4-4.5)."""
    if model.static_key[6]:
        return F + model.eta * p.gmass * p.v
    return F


@pytest.fixture(scope="module")
def periodic_state():
    # sheared box, so pairs cross the Lees-Edwards boundary too
    return random_state(n=24, phi=0.8, seed=3, gamma=0.37)


@pytest.fixture(scope="module")
def cluster_state():
    """A finite cluster far from every boundary: r_i x F_i can be summed literally."""
    rng = np.random.default_rng(11)
    n = 14
    diam = np.where(np.arange(n) < n // 2, 1.0, 1 / 1.4)
    q = np.zeros((n, 3))
    q[:, :2] = 10.0 + rng.uniform(0.0, 2.6, (n, 2))
    q[:, 2] = rng.normal(0, 0.3, n)
    p = make_packing(q, diam, L=30.0, v=rng.normal(0, 0.1, (n, 3)))
    p.ensure_contacts()
    m, *_ = touching_mask(p)
    p.contacts.xi[m] = rng.normal(0, 0.05, (int(m.sum()), 2))
    p.contacts.touch[m] = 1
    return p


@pytest.mark.parametrize("model", MODELS, ids=model_id)
def test_newton_third_law_and_torque_balance(model, periodic_state, cluster_state):
    for p in (periodic_state, cluster_state):
        F, obs = evaluate_forces(p, model)
        assert obs["contacts"] > 10, "the random state must have contacts"
        Fp = _drag_free(F, p, model)
        # (1) total force of pair forces vanishes.  Each pair adds fx to i and subtracts the
        # same double from j, so only the summation round-off of np.sum remains:
        # |sum| <= (number of terms) eps max|term|.
        fmax = np.abs(Fp[:, :2]).max()
        assert np.all(np.abs(Fp[:, :2].sum(axis=0)) <= 4 * p.n * EPS * fmax), Fp.sum(axis=0)
        if model.static_key[6]:
            # drag is -eta m_i v_i on translation, -eta (4I/d^2) on l (Eqs. 4.4-4.5)
            np.testing.assert_allclose(F - Fp, -model.eta * p.gmass * p.v, rtol=1e-14,
                                       atol=1e-15)
        if not model.frictional:
            assert np.all(Fp[:, 2] == 0.0), "a frictionless model carries no contact torques"

        # (2) per pair: Newton's third law and F~^l_i = F~^l_j, bitwise (the kernel adds the
        # same double to both grains), and the angular-momentum identity of Eq. 3.5
        mask, rx, ry, k, xn = touching_mask(p)
        c = p.contacts
        v0 = np.zeros_like(p.v) if model.static_key[6] else None
        tot_pairs = np.zeros((p.n, 3))
        ang = 0.0
        ang_expected = 0.0
        scale = 0.0
        for a in np.flatnonzero(mask):
            i, j = c.pi[a], c.pj[a]
            Fij, _ = pair_forces(p, model, i, j, xi=c.xi[a], v=v0 if v0 is not None else p.v)
            assert Fij[i, 0] == -Fij[j, 0] and Fij[i, 1] == -Fij[j, 1]
            assert Fij[i, 2] == Fij[j, 2]
            others = np.delete(np.arange(p.n), [i, j])
            assert np.all(Fij[others] == 0.0)
            tot_pairs += Fij
            fx, fy = Fij[i, 0], Fij[i, 1]
            r = math.hypot(rx[a], ry[a])
            nx, ny = rx[a] / r, ry[a] / r
            Ti = 0.5 * p.diam[i] * Fij[i, 2]      # T = (d/2) F~^l
            Tj = 0.5 * p.diam[j] * Fij[j, 2]
            # torque about the origin of f on i at r_i and -f on j's image at r_i - r_ij
            ang += _cross(rx[a], ry[a], fx, fy) + Ti + Tj
            ang_expected += -xn[a] * _cross(nx, ny, fx, fy)
            scale += r * math.hypot(fx, fy)
        # the sum of single-pair evaluations is the full evaluation (pair additivity);
        # different summation order -> round-off of a sum of <= 6 terms per grain
        np.testing.assert_allclose(tot_pairs, Fp, rtol=0, atol=64 * EPS * max(fmax, 1e-300))
        # identity of Eq. 3.5: round-off of a sum over contacts, each term ~ r |f|
        assert abs(ang - ang_expected) <= 64 * EPS * scale, (ang, ang_expected)
        if not model.frictional:
            assert abs(ang) <= 64 * EPS * scale
        if p is cluster_state:
            # literal angular-momentum balance of the whole cluster (no images involved)
            lit = np.sum(_cross(p.q[:, 0], p.q[:, 1], Fp[:, 0], Fp[:, 1])
                         + 0.5 * p.diam * Fp[:, 2])
            big = np.sum(np.hypot(p.q[:, 0], p.q[:, 1]) * np.abs(Fp[:, :2]).sum(axis=1))
            assert abs(lit - ang_expected) <= 64 * EPS * big, (lit, ang_expected)


def _radial_third_derivative_bound(xn, r, hertz):
    """Bound on |d^3 U/ds^3| of one contact along a unit coordinate direction.

    U = phi(xi_N(r)); for a radial function, |d^3/ds^3| <= |phi'''| + 3|phi''|/r + 3|phi'|/r^2.
    Hertz phi = (2/5) xi^{5/2}: phi' = xi^{3/2}, phi'' = (3/2) xi^{1/2}, phi''' = (3/4) xi^{-1/2}.
    Hooke phi = xi^2/2: phi' = xi, phi'' = 1, phi''' = 0.
    """
    if hertz:
        return 0.75 / np.sqrt(xn) + 4.5 * np.sqrt(xn) / r + 3 * xn**1.5 / r**2
    return 3.0 / r + 3 * xn / r**2


@pytest.mark.parametrize("normal", ["hertz", "hooke"])
def test_frictionless_force_is_minus_gradient_of_energy(normal):
    p = random_state(n=16, phi=0.8, seed=5, gamma=-0.61)
    model = ContactModel(normal=normal, kt=0.0)
    h = 1e-6
    F, obs = evaluate_forces(p, model)
    mask, rx, ry, k, xn = touching_mask(p)
    # the central difference must not straddle a contact's opening (U is only C^1/C^2 there)
    gap = np.abs(0.5 * (p.diam[p.contacts.pi] + p.diam[p.contacts.pj]) - np.hypot(rx, ry))
    assert gap.min() > 10 * h
    bound = np.zeros(p.n)
    b = _radial_third_derivative_bound(xn[mask], np.hypot(rx, ry)[mask], normal == "hertz")
    np.add.at(bound, p.contacts.pi[mask], b)
    np.add.at(bound, p.contacts.pj[mask], b)
    U0 = obs["energy"]
    q0 = p.q.copy()
    for i in range(p.n):
        for a in range(2):
            p.q[i, a] = q0[i, a] + h
            Up = evaluate_forces(p, model)[1]["energy"]
            p.q[i, a] = q0[i, a] - h
            Um = evaluate_forces(p, model)[1]["energy"]
            p.q[i, a] = q0[i, a]
            fd = -(Up - Um) / (2 * h)
            # truncation h^2/6 |U'''| (bound above) + round-off of two energies ~ |U| eps / h
            tol = h**2 / 6 * bound[i] + 8 * U0 * EPS / h
            assert abs(fd - F[i, a]) <= tol, (i, a, fd, F[i, a], tol)
    assert np.all(F[:, 2] == 0.0)


def _work_defect(eps_amp, projection, M=400, seed=7):
    """Walk q0 -> q0 + eps D in M steps with the kernel's increment rule (update=True, dq = step)
    on a harmonic packing whose histories start at zero; return (defect, U_T, contacts stable).

    defect = U(end) - U(start) - W with W = -sum_k (F_k + F_{k+1})/2 . dq (trapezoid): zero for
    a true potential up to the trapezoid error O(M h^3)."""
    model = ContactModel(normal="hooke", kt=1.0, tangential="linear", projection=projection)
    p = random_state(n=16, phi=0.8, seed=seed)
    p.contacts.clear_history()
    p.v[:] = 0
    rng = np.random.default_rng(seed + 1)
    D = rng.normal(0.0, 1.0, (p.n, 3))
    D /= np.abs(D).max()
    step = (eps_amp / M) * D
    F0, o0 = evaluate_forces(p, model, update=True)
    ncont = o0["contacts"]
    touch0 = p.contacts.touch.copy()
    U0 = o0["energy"]
    W = 0.0
    stable = True
    for _ in range(M):
        p.q += step
        F1, o1 = evaluate_forces(p, model, update=True, dq=step)
        W -= 0.5 * np.sum((F0 + F1) * step)
        F0 = F1
        stable &= o1["contacts"] == ncont
    stable &= np.array_equal(p.contacts.touch, touch0)
    UT = 0.5 * np.sum(p.contacts.xi**2)
    return o1["energy"] - U0 - W, UT, stable


def test_linear_tangential_spring_without_projection_is_a_potential_to_second_order():
    """Harmonic model, linear spring, no projection: U = sum k_N xi_N^2/2 + k_T |xi_T|^2/2 with
    xi_T advanced by the kernel's rule obeys dU = -F.dq up to the normal component of xi_T.

    Derivation: dxi_T = P dr + u dl (P = 1 - n n), f_T = -k_T xi_T, so
    dU + F.dq = -k_T (xi_T . n)(n . dr).  Along a path of amplitude eps from xi_T = 0,
    xi_T ~ eps and xi_T . n ~ eps^2 (n turns by ~eps), so the defect is O(eps^3) while the
    tangential energy is O(eps^2): the work identity holds to second order, not exactly.
    """
    amps = np.array([1e-3, 2e-3, 4e-3])
    res = [_work_defect(a, projection=False) for a in amps]
    defects = np.array([abs(r[0]) for r in res])
    UT = np.array([r[1] for r in res])
    assert all(r[2] for r in res), "a contact opened or closed along the path"
    # tangential energy is second order in the amplitude: ratio 4 per doubling up to O(eps)
    np.testing.assert_allclose(UT[1:] / UT[:-1], 4.0, rtol=0.05)
    # defect is third order: fitted slope 3 within the O(eps) relative correction of the next
    # order (amplitudes <= 4e-3 d, geometric factors <= 1/r ~ 1: |slope - 3| < 0.2 is generous)
    slope = np.polyfit(np.log(amps), np.log(defects), 1)[0]
    assert abs(slope - 3.0) < 0.2, (slope, defects)
    # and small relative to the tangential energy (relative defect O(eps) with O(1) prefactor)
    assert np.all(defects / UT < 10 * amps), defects / UT


def test_projected_spring_obeys_the_work_identity_in_the_continuum_limit():
    """With the projection (Eq. 4.10) xi_T . n = 0 is enforced, so the defect
    -k_T (xi_T . n)(n . dr) of the continuous rule vanishes; what is left is the projection's
    discrete loss k_T (xi_T . dn)^2 / 2 per step = O(h^2) per step, O(eps^3 / M) over the path:
    halving the step halves the defect (first order in the step)."""
    d200 = abs(_work_defect(4e-3, projection=True, M=200)[0])
    d400 = abs(_work_defect(4e-3, projection=True, M=400)[0])
    d_noproj = abs(_work_defect(4e-3, projection=False, M=400)[0])
    # ratio 2 up to the O(1/M) correction of the next order in the step
    assert 1.9 < d200 / d400 < 2.1, (d200, d400)
    # and far below the step-independent defect of the unprojected rule
    assert d400 < 0.05 * d_noproj, (d400, d_noproj)


# every branch of the kernel (Hertz/Hooke normal, Hertz/linear tangential, projection on/off,
# slip on/off, contact dashpots, drag, frictionless) in four models: the former kernel is
# compiled only for these (each compilation costs seconds)
FORMER_CASES = [ContactModel(normal="hertz", kt=0.7, mu=0.3, damping="contact", eta=0.8),
                ContactModel(normal="hooke", kt=0.7, projection=False, damping="drag", eta=0.8),
                ContactModel(normal="hooke", kt=0.7, tangential="hertz", mu=0.3,
                             damping="contact", eta=0.8),
                ContactModel(normal="hertz", kt=0.0)]


@pytest.mark.parametrize("model", FORMER_CASES, ids=model_id)
def test_kernel_matches_former_kernel_to_roundoff(model, periodic_state, cluster_state):
    """The package's kernel (stored pair images, FMA contraction, forces.FASTMATH) against the
    former kernel (tests/reference_loops.reference_force_kernel: floor() per pair, no
    contraction).  Same pairs, same images, same summation order: only the rounding of the
    contracted a*b + c differs, by <= eps/2 relative per contraction.  A pair force passes
    through <= ~30 roundings whose errors are relative to the largest term it combines (k_N
    xi_N, k_T |xi_T|, eta |v|), so per grain |dF_i| <= 64 eps sum_pairs |pair force on i| (the
    same allowance as the pair-additivity check above), plus eps eta m |v| for the drag."""
    from reference_loops import reference_force_kernel
    from thesis_repro.kernel.forces import force_kernel
    for p in (periodic_state, cluster_state):
        c = p.contacts
        out = []
        for kern in (force_kernel(model.static_key), reference_force_kernel(model.static_key)):
            F = np.empty((p.n, 3))
            obs = np.zeros(4)
            xi, touch = c.xi.copy(), c.touch.copy()
            dq = 1e-3 * np.cos(np.arange(3 * p.n)).reshape(p.n, 3)
            kern(p.q, p.v, dq, p.diam, p.gmass, p.L, p.offset, 0.3 * p.L, 1e-3 * p.L, c.pi, c.pj,
                 xi, touch, model.params(), True, F, obs)
            out.append((F, obs, xi, touch))
        (Fn, on, xin, tn), (Fo, oo, xio, to) = out
        assert np.array_equal(tn, to)
        assert on[3] == oo[3]
        scale = np.zeros(p.n)
        mask = touching_mask(p)[0]
        for a in np.flatnonzero(mask):
            i, j = c.pi[a], c.pj[a]
            Fij, _ = pair_forces(p, model, i, j, xi=c.xi[a], touch=c.touch[a])
            scale[i] += np.abs(Fij[i]).max()
            scale[j] += np.abs(Fij[j]).max()
        scale += EPS * model.eta * np.abs(p.gmass * p.v).max(axis=1) / (64 * EPS)
        assert np.all(np.abs(Fn - Fo).max(axis=1) <= 64 * EPS * scale + 1e-300)
        ximax = max(np.abs(xio).max(), 1e-300)
        assert np.abs(xin - xio).max() <= 64 * EPS * ximax
        # U is a sum of positive terms; sum f^x r^y etc. are bounded by sum |f| |r| <= the
        # per-grain scales times d_max (each pair counted once for each of its two grains)
        assert abs(on[0] - oo[0]) <= 64 * EPS * len(c.pi) * abs(oo[0])
        for a in (1, 2):
            assert abs(on[a] - oo[a]) <= 64 * EPS * scale.sum() * p.diam.max()


@pytest.mark.parametrize("model", all_models(), ids=model_id)
def test_kernel_without_observables_gives_the_same_forces(model, periodic_state):
    """pair_kernel(observe=False), the integrators' kernel, against observe=True: the
    observables are a side sum that no force depends on, so F, xi_T and the touch flags are
    equal bit for bit, and obs is not written (a NaN sentinel stays NaN)."""
    from thesis_repro.kernel.forces import contact_distances, pair_images, pair_kernel
    p, c = periodic_state, periodic_state.contacts
    kimg = np.empty(len(c.pi), np.int32)
    mimg = np.empty(len(c.pi), np.int32)
    pair_images(p.q, c.pi, c.pj, p.L, p.offset, kimg, mimg)
    dsum = contact_distances(p.diam, c.pi, c.pj)
    dq = 1e-3 * np.cos(np.arange(3 * p.n)).reshape(p.n, 3)
    out = []
    for observe in (True, False):
        F = np.empty((p.n, 3))
        obs = np.full(4, np.nan)
        xi, touch = c.xi.copy(), c.touch.copy()
        pair_kernel(model.static_key, observe=observe)(
            p.q, p.v, dq, p.diam, p.gmass, p.L, p.offset, 0.3 * p.L, 1e-3 * p.L, c.pi, c.pj,
            kimg, mimg, dsum, xi, touch, model.params(), True, F, obs)
        out.append((F, xi, touch, obs))
    (F1, xi1, t1, o1), (F0, xi0, t0, o0) = out
    assert np.array_equal(F1, F0) and np.array_equal(xi1, xi0) and np.array_equal(t1, t0)
    assert np.all(np.isfinite(o1)) and np.all(np.isnan(o0))


def _long_double_forces(p):
    """Frictionless Hooke forces in extended precision (64-bit mantissa) from the same stored
    coordinates, and per grain the sum of the pair-force magnitudes."""
    c = p.contacts
    i, j = c.pi, c.pj
    q = p.q.astype(np.longdouble)
    L = np.longdouble(p.L)
    rx = q[i, 0] - q[j, 0]
    ry = q[i, 1] - q[j, 1]
    k = np.floor(ry / L + 0.5)
    ry -= k * L
    rx -= k * np.longdouble(p.offset)
    rx -= L * np.floor(rx / L + 0.5)
    r = np.sqrt(rx * rx + ry * ry)
    ds = (p.diam[i] + p.diam[j]).astype(np.longdouble) / 2
    f = np.where(r < ds, ds - r, 0) / r
    F = np.zeros((p.n, 2), np.longdouble)
    A = np.zeros(p.n, np.longdouble)
    for a, comp in ((0, rx), (1, ry)):
        np.add.at(F[:, a], i, f * comp)
        np.add.at(F[:, a], j, -f * comp)
    np.add.at(A, i, np.abs(f) * r)
    np.add.at(A, j, np.abs(f) * r)
    return F.astype(float), A.astype(float)


def test_force_roundoff_does_not_grow_with_the_box():
    """A random N = 256 state tiled 8 x 8 (N = 16384, L ~ 104 d), sheared (offset gamma L) and
    moved 7.3 L from the origin (unwrapped coordinates ~ 800 d): the kernel's forces equal the
    extended-precision forces from the same coordinates to the round-off of the pair forces
    themselves, |dF_i| <= 64 eps sum_pairs |f| (the allowance of the tests above), at N = 256
    and at N = 16384 alike.  Relative vectors across the periodic boundary are summed
    error-free (forces._image_separation); the plain sequence q_i - q_j - k offset - m L
    rounds intermediate values of size L and misses this bound by a factor ~7 at L ~ 104 d."""
    from thesis_repro import new_packing
    from thesis_repro.studies.appX_atlas import tile_packing
    base = new_packing(256, 0.9, seed=1)
    for reps in (1, 8):
        p = tile_packing(base, reps)
        p.gamma = 0.37
        p.q[:, :2] += 7.3 * p.L
        F, obs = evaluate_forces(p, ContactModel("hooke"))
        assert obs["contacts"] > p.n
        Fl, A = _long_double_forces(p)
        assert np.all(np.abs(F[:, :2] - Fl).max(axis=1) <= 64 * EPS * A + 1e-300)
