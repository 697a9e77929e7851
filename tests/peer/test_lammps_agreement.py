"""Cross-validation of the contact law and the integrator against LAMMPS GRANULAR.

Both codes integrate the same N = 64 packing (Hooke normal law k_N = 1, linear tangential
spring k_T = 1 with history and projection, dt = 0.01) with velocity Verlet, Eqs. (2.42)-(2.44)
(LAMMPS: fix nve/sphere disc, pair gran/hooke/history, fix enforce2d), and we compare
positions, velocities, angular velocities, forces, torques and per-contact tangential forces.

Tolerance: 1e-10 relative (the agreement target).  Both codes evaluate the same floating-point
expressions in a different order, so they agree to round-off, ~1e-16 per operation; over 200
steps of a dense packing the measured disagreement is 1e-14..1e-12 (a chaotic system amplifies
round-off, but over t = 2 t0 only by ~10^2..10^4).  1e-10 leaves that margin and is still
seven orders below any convention difference found (those give 1e-5..1e-2).

Convention differences found (see lammps_bridge's table and /work/notes/peer_readme.md):
* LAMMPS weights the dashpots by meff = m_i m_j / (m_i + m_j); ours are absolute.  Exact match
  with all masses equal (m = 1) and gamma_n = gamma_t = eta / meff = 2 eta.
* LAMMPS has no mu = inf: xmu <= 1e4, and with dashpots the total normal force
  |k_N xi_N - eta v_N| passes through zero just before a contact opens, so the cap acts in
  LAMMPS's "no-slip" runs.  We compare our mu = inf where the cap provably never acts, and our
  mu = 1e4 where it does.
* LAMMPS's setup force (the first evaluation of a run) does not update the history and, when
  |shear| = 0 and the cap applies, sets f_T = 0; we cap it.  Runs with slip and dashpots
  therefore start from rest (then the first f_T is zero in both).
* fix deform (LAMMPS 2025.7.22) changes the box at end_of_step: the force at step s uses the
  tilt of step s-1; ours uses gamma(t + dt) (Eq. 2.42 applied to the images).  No exact match
  for a shear rate; a static tilt matches exactly.
"""
import math

import numpy as np
import pytest

import thesis_repro as tr
from lammps_bridge import (LammpsGranular, compare_runs, final_force, our_contact_forces,
                           perturbed_packing, to_ours)

TOL = 1e-10      # the agreement target; measured disagreement is 1e-14..1e-12 (module docstring)
DT = 0.01        # thesis time step, 0.01 t0
HOOKE = dict(normal="hooke", kt=1.0)

# (model, packing options): vigorous states (kicks 0.02 d, velocities 0.05 d/t0) so that
# contacts open and close and slip happens within 200 steps.
CASES = {
    "elastic": (tr.ContactModel(**HOOKE), dict(dx=0.02, dv=0.05)),
    "slip": (tr.ContactModel(**HOOKE, mu=0.1), dict(dx=0.02, dv=0.05)),
    "dashpots": (tr.ContactModel(**HOOKE, damping="contact", eta=0.5),
                 # gentle: no contact passes through zero total normal force, so LAMMPS's
                 # xmu = 1e4 cap never acts and our mu = inf is comparable (asserted below)
                 dict(dx=0.002, dv=0.005, equal_mass=True)),
    # seed 7: a state in which LAMMPS's xmu = 1e4 cap does act (asserted below)
    "dashpots_cap1e4": (tr.ContactModel(**HOOKE, damping="contact", eta=0.5, mu=1e4),
                        dict(dx=0.02, dv=0.05, equal_mass=True, seed=7)),
    "dashpots_slip": (tr.ContactModel(**HOOKE, damping="contact", eta=0.5, mu=0.1),
                      # from rest: see the setup difference in the module docstring
                      dict(dx=0.02, dv=0.0, equal_mass=True)),
    "drag": (tr.ContactModel(**HOOKE, damping="drag", eta=1.0), dict(dx=0.02, dv=0.05)),
    "drag_slip": (tr.ContactModel(**HOOKE, damping="drag", eta=1.0, mu=0.1),
                  dict(dx=0.02, dv=0.05)),
}


def _assert_agree(err, what):
    bad = {k: v for k, v in err.items() if k in ("x", "v", "omega", "F0", "F", "ft")
           and not v < TOL}
    assert not bad, f"{what}: disagreement with LAMMPS above {TOL:g}: {bad} (all: {err})"


@pytest.mark.parametrize("name", list(CASES))
def test_forces_and_torques_after_one_step(peer_base, name):
    """Forces, torques (2T/d), positions, velocities after one step and per-contact tangential
    forces agree with LAMMPS; the first step tests the history increment rule (xi_T from dt Q
    with the normal at the new position, projected)."""
    model, opts = CASES[name]
    p = perturbed_packing(peer_base, **opts)
    err = compare_runs(p, model, DT, 1)
    assert err["contacts"] > 50, err      # a dense contact network was compared
    _assert_agree(err, f"{name}, 1 step")


@pytest.mark.parametrize("name", list(CASES))
def test_trajectory_200_steps(peer_base, name):
    """Trajectories over 200 steps (t = 2 t0) agree with LAMMPS at every step."""
    model, opts = CASES[name]
    p = perturbed_packing(peer_base, **opts)
    err = compare_runs(p, model, DT, 200)
    _assert_agree(err, f"{name}, 200 steps")


def test_no_slip_comparison_is_well_posed(peer_base):
    """The 'dashpots' case compares our mu = inf with LAMMPS's xmu = 1e4: valid only if the
    cap never acts along that trajectory, i.e. our mu = 1e4 run is bit-identical to mu = inf."""
    model, opts = CASES["dashpots"]
    p = perturbed_packing(peer_base, **opts)
    a, b = p.copy(), p.copy()
    ta = tr.velocity_verlet(a, model, DT, 200, record_every=1)
    tb = tr.velocity_verlet(b, model.with_(mu=1e4), DT, 200, record_every=1)
    assert np.array_equal(ta, tb), "the 1e4 cap acts in the gentle case: not comparable"


def test_lammps_no_slip_means_mu_1e4(peer_base):
    """Convention difference: LAMMPS's 'no slip' is xmu = 1e4 (its largest value).  With
    dashpots the total normal force k_N xi_N - eta v_N passes through zero as a contact
    opens, and there the cap |f_T| <= 1e4 |f_N| acts.  In the 'dashpots_cap1e4' state our
    mu = inf trajectory departs from mu = 1e4 (by more than 1e-6), and LAMMPS follows mu = 1e4
    (test_trajectory_200_steps), not mu = inf."""
    model, opts = CASES["dashpots_cap1e4"]
    p = perturbed_packing(peer_base, **opts)
    a, b = p.copy(), p.copy()
    ta = tr.velocity_verlet(a, model.with_(mu=math.inf), DT, 200, record_every=1)
    tb = tr.velocity_verlet(b, model, DT, 200, record_every=1)
    assert np.max(np.abs(ta - tb)) > 1e-6, "expected the 1e4 cap to act in this state"
    err = compare_runs(p, model.with_(mu=math.inf), DT, 200)
    assert err["v"] > 1e-6, f"LAMMPS agreed with mu = inf although the cap acts: {err}"


@pytest.mark.parametrize("gamma", [0.1, 0.45])
def test_static_tilted_box(peer_base, gamma):
    """Sheared box at fixed strain: our Lees–Edwards offset gamma L equals LAMMPS's triclinic
    tilt xy (lattice vectors (L, 0) and (xy, L)); 200 steps with dashpots and slip agree."""
    model = tr.ContactModel(**HOOKE, damping="contact", eta=0.5, mu=0.1)
    p = perturbed_packing(peer_base, dx=0.02, dv=0.0, equal_mass=True)
    tr.step_strain(p, gamma)
    err = compare_runs(p, model, DT, 200)
    _assert_agree(err, f"tilt gamma = {gamma}")


def _pair_across_boundary():
    """Two unit discs overlapping by 0.5 d across the y boundary of a 10 d box, at rest."""
    from thesis_repro.kernel.neighbors import Contacts
    from thesis_repro.kernel.packing import Packing
    q = np.array([[5.0, 0.3, 0.0], [5.0, 9.8, 0.0]])
    d = np.ones(2)
    return Packing(q, np.zeros((2, 3)), d, np.ones(2), d**2 / 8, 10.0, 0.0, Contacts())


def test_sheared_images_velocity_convention():
    """Shear rate: the relative velocity across the sheared boundary, v_i - v_j - k gamma_dot L
    (image of j at r_j + k (gamma L, L)), equals LAMMPS's (fix deform xy erate, remap v: ghost
    velocities shifted by h_rate).  Checked on the first force evaluation, where both codes use
    the same box: a pair at rest across the boundary feels the dashpot -eta gamma_dot L in x."""
    gdot = 0.01
    model = tr.ContactModel(**HOOKE, damping="contact", eta=0.5)
    p = _pair_across_boundary()
    with LammpsGranular(p, model, DT, gamma_dot=gdot, dump_every=1) as lm:
        lm.run(1)
        tj = lm.trajectory()
    F0, _ = tr.evaluate_forces(p, model, gamma_dot=gdot)
    _, _, G0 = to_ours(p.q, tj["x"][0], tj["v"][0], tj["omega"][0], tj["f"][0],
                       tj["torque"][0], p.diam, p.L, p.offset, gdot)
    np.testing.assert_allclose(G0, F0, rtol=0, atol=TOL * np.abs(F0).max())
    # the image of the upper disc below the box moves at -gamma_dot L in x, so the lower disc
    # slides at +gamma_dot L relative to it; n is along y, so this is all tangential:
    # f^x = -eta gamma_dot L with eta = 0.5
    assert F0[0, 0] == pytest.approx(-0.5 * gdot * p.L, rel=1e-12)


def test_sheared_images_dense_first_force(peer_base):
    """Same convention in the dense packing: first force evaluation under a shear rate (all
    pairs across the sheared boundary carry the image velocity) agrees with LAMMPS."""
    gdot = 1e-2
    model = tr.ContactModel(**HOOKE, damping="contact", eta=0.5)
    p = perturbed_packing(peer_base, dx=0.02, dv=0.05, equal_mass=True)
    with LammpsGranular(p, model, DT, gamma_dot=gdot, dump_every=1) as lm:
        lm.run(1)
        tj = lm.trajectory()
    F0, _ = tr.evaluate_forces(p.copy(), model, gamma_dot=gdot)
    _, _, G0 = to_ours(p.q, tj["x"][0], tj["v"][0], tj["omega"][0], tj["f"][0],
                       tj["torque"][0], p.diam, p.L, p.offset, gdot)
    assert np.max(np.abs(G0 - F0)) < TOL * np.max(np.abs(F0))


def test_fix_deform_lags_one_step():
    """Why a shear *rate* cannot match exactly: LAMMPS 2025.7.22's fix deform changes the tilt
    at end_of_step, so its force at step 1 uses the tilt of step 0, whereas our velocity Verlet
    uses gamma(t0 + dt).  On the two-disc pair (no dashpots; both move only along y in the
    first step) LAMMPS's step-1 force equals ours evaluated with the history of the step but
    the strain of step 0, and differs from ours at gamma(t0 + dt) by k_N |n_x| ~ gamma_dot dt L / r."""
    gdot = 0.01
    model = tr.ContactModel(**HOOKE)
    p = _pair_across_boundary()
    with LammpsGranular(p, model, DT, gamma_dot=gdot, dump_every=1) as lm:
        lm.run(1)
        tj = lm.trajectory()
    f1_lmp = tj["f"][1]
    ours = p.copy()
    tr.velocity_verlet(ours, model, DT, 1, gamma_dot=gdot)
    F1 = final_force(ours, model, DT, gamma_dot=gdot)
    lagged = ours.copy()
    lagged.gamma -= gdot * DT
    F1_lag, _ = tr.evaluate_forces(lagged, model, update=False)
    scale = np.abs(F1[:, :2]).max()
    # with the lagged tilt: the remaining difference is the history's normal part O((gdot dt)^2)
    assert np.max(np.abs(f1_lmp - F1_lag[:, :2])) < 1e-5 * scale
    # with our tilt: the normal force tilts by the extra offset (gdot dt L) / r ~ 2e-3 of f_N
    assert np.max(np.abs(f1_lmp - F1[:, :2])) > 1e-4 * scale


def test_contact_force_readback(peer_base):
    """The per-contact readback itself: pair->single() after a zero-step run equals
    -(k_T xi_T + eta v_T) (capped) for every touching pair, at the initial state (xi_T = 0, so
    only dashpots) — checks the pair matching and the orientation (force on i from j, i < j)."""
    model = tr.ContactModel(**HOOKE, damping="contact", eta=0.5)
    p = perturbed_packing(peer_base, dx=0.02, dv=0.05, equal_mass=True)
    with LammpsGranular(p, model, DT) as lm:
        i, j, ft = lm.contact_forces()
    p.ensure_contacts()
    tr.evaluate_forces(p, model, update=True)      # mark touching pairs, xi stays 0
    oi, oj, oft = our_contact_forces(p, model)
    assert np.array_equal(i, oi) and np.array_equal(j, oj)
    assert np.max(np.abs(ft - oft)) < TOL * np.max(np.abs(oft))
