"""Integrators: energy conservation of velocity Verlet (Eqs. 2.42-2.44), FIRE to F_Th with a
status, and tangential history that survives neighbor-list rebuilds."""
from __future__ import annotations

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro import ContactModel
from thesis_repro.kernel.integrate import NotConvergedError, evaluate_forces, fire
from thesis_repro.protocols.prepare import F_TH, compress, random_start, rescale_to, residual

from kernel_helpers import random_state, touching_mask
from thesis_repro.kernel.integrate import SORT_WIDTH
from thesis_repro.kernel.neighbors import spatial_order

HOOKE = ContactModel(normal="hooke", kt=0.0)
HERTZ = ContactModel(normal="hertz", kt=0.0)


@pytest.fixture(scope="module")
def hooke_packing():
    """N = 32 harmonic packing at phi = 0.90, force balanced to F_Th (compression steps 1e-2)."""
    p = random_start(32, HOOKE, seed=21)
    snaps = compress(p, HOOKE, [0.90], increment=1e-2)
    return snaps[0.90][0]


@pytest.fixture(scope="module")
def hertz_packing_status():
    """N = 64 Hertz packing compressed from 0.6 to phi = 0.90 in steps of 1e-2, FIRE to F_Th."""
    p = random_start(64, HERTZ, seed=5)
    snaps = compress(p, HERTZ, [0.90], increment=1e-2)
    return snaps[0.90]


def _energy_error(p0, model, dt, T=8.0, v_scale=1e-5, chunk=10, seed=0):
    """max_t |E(t) - E(0)| of a run of duration T from small random velocities, and whether the
    set of touching pairs stayed the same throughout."""
    p = p0.copy()
    rng = np.random.default_rng(seed)
    p.v[:] = rng.normal(0.0, v_scale, p.v.shape)
    if not model.frictional:
        p.v[:, 2] = 0.0
    p.v[:, :2] -= p.v[:, :2].mean(axis=0)
    p.ensure_contacts()
    mask0 = touching_mask(p)[0]
    pairs0 = (p.contacts.pi[mask0].copy(), p.contacts.pj[mask0].copy())

    def energy():
        _, obs = evaluate_forces(p, model, v=np.zeros_like(p.v))
        return obs["energy"] + 0.5 * np.sum(p.gmass * p.v**2)

    E0 = energy()
    err = 0.0
    stable = True
    nchunks = int(round(T / (dt * chunk)))
    for _ in range(nchunks):
        tr.velocity_verlet(p, model, dt, chunk)
        err = max(err, abs(energy() - E0))
        m = touching_mask(p)[0]
        stable &= (np.array_equal(p.contacts.pi[m], pairs0[0])
                   and np.array_equal(p.contacts.pj[m], pairs0[1]))
    return err, stable, E0


DTS = np.array([0.02, 0.01, 0.005, 0.0025])


@pytest.mark.parametrize("model", [HOOKE, ContactModel(normal="hooke", kt=1.0,
                                                       tangential="linear", projection=False)],
                         ids=["frictionless", "linear-spring-noproj"])
def test_velocity_verlet_energy_error_scales_as_dt_squared(hooke_packing, model):
    """Verlet is symplectic for a conservative force: the energy error stays bounded and is
    O(dt^2) (modified Hamiltonian H + O(dt^2)).  Velocities 1e-5 d/t0 give displacements
    ~ 1e-5 d, far below the smallest overlap or gap (checked: no contact opens or closes)."""
    p0 = hooke_packing.copy()
    if model.frictional:
        tr.switch_on_friction(p0)
    errs = []
    for dt in DTS:
        e, stable, E0 = _energy_error(p0, model, dt)
        assert stable, f"a contact opened or closed at dt={dt}"
        errs.append(e)
    errs = np.array(errs)
    slope = np.polyfit(np.log(DTS), np.log(errs), 1)[0]
    # leading error term dt^2 with relative corrections O((omega_max dt)^2); omega_max ~
    # (z k_N / m_small)^{1/2} ~ 4 / t0, so at dt <= 0.02 the correction is <= 1%: |slope-2|<0.1
    assert abs(slope - 2.0) < 0.1, (slope, errs)
    # the error is a small fraction of the kinetic energy (N/2 * 3 (1e-5)^2 ~ 1e-9)
    assert errs.max() < 1e-2 * 32 * 1e-10, errs


def test_fire_reaches_threshold_on_hertz_packing(hertz_packing_status):
    p, st = hertz_packing_status
    assert isinstance(st, tr.RelaxStatus)
    assert st.converged and st.method == "FIRE" and st.tol == F_TH
    assert st.residual < F_TH and st.iterations > 0
    assert p.phi == pytest.approx(0.90, abs=1e-12)
    # independent re-evaluation of the force (fresh neighbor check, zero velocities)
    assert residual(p, HERTZ) < F_TH
    F, obs = evaluate_forces(p, HERTZ)
    assert obs["contacts"] > 64                     # jammed: z > 2 on average
    assert np.max(np.abs(F)) == pytest.approx(st.residual, rel=1e-6, abs=1e-16)


def test_capped_fire_reports_not_converged_with_residual(hertz_packing_status):
    p = hertz_packing_status[0].copy()
    rescale_to(p, 0.905)                             # unbalance it
    before = residual(p, HERTZ)
    st = tr.fire(p, HERTZ, F_TH, max_iter=25)
    assert not st.converged and not bool(st)
    assert st.iterations == 25
    # the residual reported is the max |F~| of the state FIRE left
    assert st.residual == pytest.approx(residual(p, HERTZ), rel=1e-12)
    assert F_TH < st.residual < before
    with pytest.raises(NotConvergedError) as exc:
        tr.fire(p, HERTZ, F_TH, max_iter=3, raise_on_failure=True)
    assert exc.value.status.iterations == 3 and "residual" in str(exc.value)
    with pytest.raises(RuntimeError, match="did not converge"):
        st.raise_if_failed()


def _run_with_skin(skin, model, nsteps=300):
    p = random_state(n=32, phi=0.86, seed=12, xi_scale=0.0, v_scale=0.05)
    p.contacts.clear_history()
    p.contacts.skin = skin
    p.contacts.qref = None                          # force a rebuild with the new skin
    p.ensure_contacts()
    m0 = touching_mask(p)[0]
    start = set(zip(p.contacts.pi[m0].tolist(), p.contacts.pj[m0].tolist()))
    nb0 = p.contacts.nbuild
    traj = tr.velocity_verlet(p, model, 0.01, nsteps, record_every=1)
    i, j, xi = p.contacts.touching()
    end = set(zip(i.tolist(), j.tolist()))
    return traj, (i, j, xi), p.contacts.nbuild - nb0, start, end


def test_history_survives_neighbor_rebuilds():
    """Frictional Hertz with dashpots: a tiny skin (rebuild almost every step) and a large skin
    give bitwise identical trajectories — the kernel sums only touching pairs in the order of
    their keys i N + j, which does not depend on which non-touching pairs the list holds, and
    the history of touching pairs is carried across every rebuild."""
    model = ContactModel(normal="hertz", kt=1.0, damping="contact", eta=0.3)
    ta, ha, nba, start, end = _run_with_skin(1e-4, model)
    tb, hb, nbb, _, _ = _run_with_skin(0.4, model)
    assert nba > 100 and nba > 10 * max(nbb, 1), (nba, nbb)
    assert start != end, "no contact opened or closed: the test would not test the reset"
    assert np.array_equal(ta, tb)
    for a, b in zip(ha, hb):
        assert np.array_equal(a, b)
    assert np.abs(ha[2]).max() > 0


def test_fire_with_history_survives_rebuilds():
    """FIRE on a frictional packing (history follows the displacements) is also independent of
    the skin, bit for bit."""
    model = ContactModel(normal="hertz", kt=1.0)
    out = []
    for skin in (1e-4, 0.4):
        p = random_state(n=32, phi=0.86, seed=13, xi_scale=0.0, v_scale=0.0)
        p.contacts.clear_history()
        p.contacts.skin = skin
        p.contacts.qref = None
        st = tr.fire(p, model, 1e-10, max_iter=3000)
        out.append((p.q.copy(), st.residual, st.iterations, p.contacts.touching()))
    assert np.array_equal(out[0][0], out[1][0])
    assert out[0][1] == out[1][1] and out[0][2] == out[1][2]
    for a, b in zip(out[0][3], out[1][3]):
        assert np.array_equal(a, b)


# --- fused loops == the literal three-pass loops (tests/reference_loops.py) ------
# The fused velocity-Verlet and FIRE loops perform, for every grain and every pair, the same
# floating-point operations as the literal transcription of Eqs. (2.42)-(2.44) / Sec. 2.3.1
# (both call the package's kernel), but they keep the particle data in cell order and sweep the
# pair list in that memory order (integrate._memory_pairs): each pair force is bit for bit the
# same, while the per-grain sums of pair forces (and FIRE's sums P, |v|^2, |F|^2) add the same
# terms in another order.  The comparison is therefore to round-off, not bitwise: a sum of <= 8
# pair forces reordered changes by <= 8 eps |f|; the coordinates then differ by at most one
# rounding, ulp(L), per step, accumulating at most linearly over the 203 steps of these short
# runs (2 t0), so |dq|, |dv|, |d xi| <= 203 ulp(L) ~ 1.8e-13 (L ~ 5.4 d).
FUSED_CASES = {
    "hertz_dashpots_slip_shear": (ContactModel("hertz", kt=2.0, tangential="hertz", mu=0.3,
                                               damping="contact", eta=1.0), -2e-3, 0.01),
    "hooke_drag_slip_shear": (ContactModel("hooke", kt=1.0, tangential="linear", mu=0.1,
                                           damping="drag", eta=0.5), 1e-3, 0.02),
    "hooke_unprojected": (ContactModel("hooke", kt=1.0, tangential="linear", projection=False),
                          0.0, 0.01),
    # fast shear: the Lees-Edwards drift |Delta gamma| L (0.05 x 0.01 x 5.4 d = 2.7e-3 d per
    # step) alone exhausts the skin 0.02 d every few steps, so the stored pair images are
    # exercised across many offset changes and rebuilds driven by the drift (same static
    # model as hooke_drag_slip_shear, so no extra compilation)
    "hooke_fast_shear": (ContactModel("hooke", kt=1.0, tangential="linear", mu=0.5,
                                      damping="drag", eta=0.5), 0.05, 0.01),
}


def _with_loop(monkeypatch, name, factory, fn):
    import thesis_repro.kernel.integrate as integ
    monkeypatch.setattr(integ, name, factory)
    try:
        return fn()
    finally:
        monkeypatch.undo()


@pytest.mark.parametrize("case", sorted(FUSED_CASES))
def test_fused_verlet_equals_reference_loop_to_roundoff(monkeypatch, case):
    from reference_loops import reference_vv_loop
    model, gdot, dt = FUSED_CASES[case]

    def run():
        p = random_state(n=32, phi=0.86, seed=4, xi_scale=0.01, v_scale=0.05, gamma=0.2)
        p.contacts.skin = 0.02                      # rebuilds during the run
        p.contacts.qref = None
        traj = tr.velocity_verlet(p, model, dt, 203, gamma_dot=gdot, record_every=7)
        return traj, p.q.copy(), p.v.copy(), p.gamma, p.contacts.touching(), p.contacts.nbuild

    ref = _with_loop(monkeypatch, "_vv_loop", reference_vv_loop, run)
    new = run()
    assert new[5] > 2, "no neighbor rebuild happened: the test would not cover it"
    p0 = random_state(n=32, phi=0.86, seed=4, gamma=0.2)
    perm = spatial_order(p0.q, p0.L, p0.offset, SORT_WIDTH)
    assert not np.array_equal(perm, np.arange(p0.n)), "the loop's memory order is the identity"
    bound = 203 * np.spacing(p0.L)
    assert new[0].shape == (29, 2, 32, 3)
    for a, b in zip(ref[:3], new[:3]):
        assert np.abs(a - b).max() <= bound
    assert ref[3] == new[3] and ref[5] == new[5]
    # the same pairs in contact, in the caller's numbering and key order
    assert np.array_equal(ref[4][0], new[4][0]) and np.array_equal(ref[4][1], new[4][1])
    assert np.abs(ref[4][2] - new[4][2]).max() <= bound


@pytest.mark.parametrize("kt", [0.0, 1.0])
def test_fused_fire_equals_reference_loop_to_roundoff(monkeypatch, kt):
    """Same FB state as the literal FIRE loop: both are within tol = 1e-11 of force balance,
    hence within tol / lambda (lambda >~ 1e-2 for the non-rattler modes of this jammed Hertz
    packing, see test_fire_matches_former_code_path_to_roundoff) <= 1e-9 d of the same minimum,
    up to the rigid translation FIRE's mixing picks (removed: mass-weighted mean).  The sums
    P = F.v etc. differ by round-off, which could flip a FIRE decision where P ~ 0; the state
    is compared, not the path."""
    from reference_loops import reference_fire_loop
    model = ContactModel("hertz", kt=kt)

    def run():
        p = random_state(n=32, phi=0.86, seed=13, xi_scale=0.0, v_scale=0.0)
        p.contacts.clear_history()
        p.contacts.skin = 0.02
        p.contacts.qref = None
        st = tr.fire(p, model, 1e-11, max_iter=20000)
        return p.q.copy(), st, p.contacts.touching(), p.mass.copy()

    ref = _with_loop(monkeypatch, "_fire_loop", reference_fire_loop, run)
    new = run()
    assert ref[1].converged and new[1].converged, "compare converged relaxations"
    d = new[0] - ref[0]
    d[:, :2] -= (ref[3] @ d[:, :2]) / ref[3].sum()
    assert np.abs(d).max() <= 1e-9
    assert np.array_equal(ref[2][0], new[2][0]) and np.array_equal(ref[2][1], new[2][1])


# --- the package's loops == the former code path (commit 84b91da) to round-off ------------------
# The former kernel (tests/reference_loops.reference_force_kernel) takes the minimum image with
# floor() at every call, sums in the caller's particle order and rounds every product; the
# package's kernel contracts a*b + c into one fused multiply-add (forces.FASTMATH).  Each
# contraction changes a pair force by at most ~eps relative, so the two paths agree to
# round-off, not bit for bit.


def _former(monkeypatch, name, factory, fn):
    from functools import partial
    return _with_loop(monkeypatch, name, partial(factory, frozen=True), fn)


def test_verlet_matches_former_code_path_to_roundoff(monkeypatch, hooke_packing):
    """2000 steps of the FB packing (phi = 0.90, N = 32) vibrating with friction on.

    Bound: a force that differs by ~eps |f| per step moves a grain by ~eps |f| dt^2 / m per
    step; over 2000 steps of a stable (near-harmonic: amplitudes 1e-3 d, no contact opens)
    vibration these errors add at most linearly, 2000 x 3.5e-16 d (one rounding of a coordinate
    of the L ~ 5 d box, ulp(4)/2 = 4.4e-16) ~ 1e-12 d in the worst case, and the positions of
    both paths are rounded onto the same grid; the assertion uses 1e-13 d, a tenth of that
    worst case, because independent roundings accumulate as a random walk (sqrt(2000) x 4.4e-16
    ~ 2e-14) and a 1e-13 discrepancy would indicate a systematic difference, not round-off."""
    from reference_loops import reference_vv_loop
    model = ContactModel("hooke", kt=1.0, tangential="linear", damping="contact", eta=0.05)
    base = hooke_packing.copy()
    tr.switch_on_friction(base)
    base.v[:] = 1e-3 * np.random.default_rng(3).standard_normal(base.v.shape)

    def run():
        p = base.copy()
        tr.velocity_verlet(p, model, 0.01, 2000)
        return p.q.copy(), p.v.copy(), p.contacts.touching()

    ref = _former(monkeypatch, "_vv_loop", reference_vv_loop, run)
    new = run()
    assert np.abs(new[0] - ref[0]).max() <= 1e-13
    assert np.abs(new[1] - ref[1]).max() <= 1e-13
    assert np.array_equal(ref[2][0], new[2][0]) and np.array_equal(ref[2][1], new[2][1])
    assert np.abs(ref[2][2] - new[2][2]).max() <= 1e-13


def test_fire_matches_former_code_path_to_roundoff(monkeypatch, hertz_packing_status):
    """FIRE after a compression increment of the N = 64 FB packing, to 1e-13, by the package's
    loop and by the former code path: the same FB state.

    Both end within tol of force balance, so each is within |F| / lambda of the exact minimum
    along a mode of stiffness lambda; the stiffest-to-softest range of a jammed Hertz packing
    at phi = 0.9 keeps lambda >~ 1e-2 k_N d^{1/2} for its non-rattler modes, i.e. <= 1e-11 d
    apart, up to the rigid translation FIRE's mixing picks (module doc of relaxers), which is
    removed (mass-weighted mean).  Rattlers (no contacts) do not move in either path."""
    from reference_loops import reference_fire_loop
    base = hertz_packing_status[0].copy()
    rescale_to(base, 0.9005)

    def run():
        p = base.copy()
        st = tr.fire(p, HERTZ, 1e-13)
        return p.q.copy(), st

    ref = _former(monkeypatch, "_fire_loop", reference_fire_loop, run)
    new = run()
    assert ref[1].converged and new[1].converged
    d = new[0][:, :2] - ref[0][:, :2]
    d -= (base.mass @ d) / base.mass.sum()
    assert np.abs(d).max() <= 1e-11, np.abs(d).max()


# --------------------------------------------------------------------------------------------
# F_Th below the resolution of double coordinates (large boxes)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fb256():
    """Frictionless harmonic FB packing, N = 256 at phi = 0.9 (L ~ 13 d), to 1e-14."""
    from thesis_repro import new_packing
    p = new_packing(256, 0.9, seed=1)
    st = fire(p, ContactModel("hooke"), 1e-14, max_iter=200_000)
    assert st.converged
    return p


def test_fire_reaches_1e14_on_a_16384_tile(fb256):
    """F_Th = 1e-14 at N = 16384 (L ~ 104 d) after a strain step, harmonic model with friction.

    The 8 x 8 tile of an FB packing is force balanced in exact arithmetic, but its coordinates,
    shifted by up to 7 L, are rounded to ulp(104) = 1.4e-14 d, which puts max |F| of the double
    positions near k ulp(L) per contact (measured 4e-14 for the tile, and plain-double FIRE after
    the strain step stands at ~3e-13 after 5000 iterations).  FIRE resolves the positions below a
    double (q + lo, Packing's internal low parts) once it nears that floor, and reaches 1e-14; the
    force evaluated afterwards from the packing agrees, and so does the one of a copy."""
    from thesis_repro.studies.appX_atlas import tile_packing
    p = tile_packing(fb256, 8)
    assert p.n == 16384
    p.contacts.clear_history()
    tr.step_strain(p, 1e-4)
    model = tr.thesis_harmonic(1.0)
    st = fire(p, model, 1e-14, max_iter=20_000)
    assert st.converged and st.residual < 1e-14
    F, _ = evaluate_forces(p, model)
    assert np.abs(F).max() < 1e-14
    F2, _ = evaluate_forces(p.copy(), model)
    assert np.abs(F2).max() < 1e-14
    # the user's q is each position rounded to a double: the low parts are below ulp(q)/2
    lo = p._fine_lo()
    assert lo is not None and np.all(np.abs(lo) <= 0.5 * np.spacing(np.abs(p.q[:, :2])))


def test_fine_positions_follow_the_users_q(fb256):
    """An edit of q (here a strain step) drops the low parts of the grains it moved: the forces
    are then exactly those of the plain double positions, bit for bit."""
    p = fb256.copy()
    p._set_fine_lo(np.full((p.n, 2), 1e-17))
    model = ContactModel("hooke")
    F_fine, _ = evaluate_forces(p, model)
    plain = fb256.copy()
    plain._set_fine_lo(None)
    F_plain, _ = evaluate_forces(plain, model)
    assert np.array_equal(F_fine, F_plain)          # a uniform lo cancels in every r_ij
    p._set_fine_lo(np.where(np.arange(p.n)[:, None] == 0, 1e-15, 0.0) * np.ones((1, 2)))
    assert not np.array_equal(evaluate_forces(p, model)[0], F_plain)
    p.q[0, 0] = p.q[0, 0]                           # no change: kept
    assert p._fine_lo() is not None
    tr.step_strain(p, 1e-6)
    tr.step_strain(plain, 1e-6)
    assert p._fine_lo() is None
    assert np.array_equal(evaluate_forces(p, model)[0], evaluate_forces(plain, model)[0])


def test_skin_test_decisions_are_the_max_displacement_test():
    """neighbors.needs_rebuild (the skin test of evaluate_forces) takes the
    decision of 2 sqrt(max_disp2) + |gamma - gref| L > skin bit for bit on finite states, also
    within a few ulps of the threshold, and answers True for every non-finite coordinate."""
    from thesis_repro.kernel.neighbors import max_disp2, needs_rebuild
    rng = np.random.default_rng(3)
    n, L = 64, 9.0
    q = np.zeros((n, 3))
    q[:, :2] = rng.uniform(0, L, (n, 2))
    q[:, 2] = rng.normal(size=n)
    decisions = set()
    for trial in range(400):
        skin = float(rng.choice([0.3, 0.1, 1e-4, 0.25]))
        gref = float(rng.uniform(-1, 1))
        gamma = gref + float(rng.choice([0.0, rng.uniform(-1, 1) * skin / L]))
        a = abs(gamma - gref) * L
        qref = q[:, :2] + rng.uniform(-1, 1, (n, 2)) * 0.1 * skin
        i = int(rng.integers(n))
        d = max(skin - a, 0.0) / 2 * (1.0 + float(rng.integers(-6, 7)) * 2.0**-52)
        th = rng.uniform(0, 2 * np.pi)
        qref[i] = q[i, :2] - d * np.array([np.cos(th), np.sin(th)])
        old = 2.0 * np.sqrt(max_disp2(q, qref)) + a > skin
        assert needs_rebuild(q, qref, L, gamma, gref, skin) == old
        decisions.add(bool(old))
    assert decisions == {True, False}
    qref = q[:, :2].copy()
    assert not needs_rebuild(q, qref, L, 0.0, 0.0, 0.3)
    for idx in [(0, 0), (5, 1), (7, 2), (n - 1, 2), (n - 1, 0)]:
        for value in (np.nan, np.inf, -np.inf):
            bad = q.copy()
            bad[idx] = value
            assert needs_rebuild(bad, qref, L, 0.0, 0.0, 0.3), (idx, value)
    badref = qref.copy()
    badref[3, 1] = np.nan
    assert needs_rebuild(q, badref, L, 0.0, 0.0, 0.3)
    assert needs_rebuild(q, qref, L, np.nan, 0.0, 0.3)
    assert needs_rebuild(q, qref, L, 0.0, np.inf, 0.3)
