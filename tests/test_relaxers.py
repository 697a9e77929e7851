"""Fast relaxers (relaxers.py): Newton polish with the exact sparse kernel Jacobian, applied
through the kernel's own tangential-history increments, and its FIRE fallback."""
import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.analysis.contacts import active_dofs, contact_geometry
from thesis_repro.protocols import relax as rx


@pytest.fixture(scope="module")
def state():
    m = tr.thesis_harmonic(1.0)
    p = tr.prepare(64, [0.90], m, seed=2, increment=1e-2, tol_intermediate=1e-10,
                   relax_method="fire")[0.9]
    for _ in range(5):
        tr.step_strain(p, 1e-3)
        tr.relax(p, m, tr.F_TH, method="fire")
    return m, p


@pytest.mark.parametrize("projection", [True, False])
def test_newton_converges_quadratically_and_matches_fire(state, projection):
    m0, p0 = state
    m = m0.with_(projection=projection)
    p = p0.copy()
    tr.relax(p, m, tr.F_TH, method="fire")
    dg = 1e-6
    a = p.copy()
    tr.step_strain(a, dg)
    b = a.copy()
    st = rx.newton_polish(a, m, tr.F_TH)
    # exact Jacobian: the affine residual ~ g dgamma ~ 3e-7 drops to round-off in <= 3 steps
    assert st.converged and st.iterations <= 3, st
    assert tr.residual(a, m) < tr.F_TH
    rf = tr.fire(b, m, tr.F_TH)
    assert rf.converged
    # The history is a path integral of the tangential displacement, so the two relaxation paths
    # end in FB states that differ at second order in the relaxation displacement
    # |u| ~ |dq/dgamma| dgamma ~ 7e-6 d: |u|^2 / r * (k_T / lambda_min) ~ 5e-10 d (r >= 0.7 d,
    # lambda_min ~ 0.2 k_N).  We allow 1e-8 d and the corresponding stress 1e-10 k_N.
    dq = np.abs(a.q - b.q).max()
    ds = abs(tr.shear_stress(a, m, symmetrized=True) - tr.shear_stress(b, m, symmetrized=True))
    assert dq < 1e-8 and ds < 1e-10, (dq, ds)


def test_newton_keeps_centre_of_mass(state):
    m, p0 = state
    a = p0.copy()
    tr.step_strain(a, 1e-5)
    com0 = a.mass @ a.q[:, :2]
    rx.newton_polish(a, m, tr.F_TH)
    # FIRE and damped dynamics conserve sum m_i q_i (sum F = 0); so must the polish (round-off
    # of a sum of 64 coordinates ~ 8 d: 64 * 8 * 1e-16)
    assert np.abs(a.mass @ a.q[:, :2] - com0).max() < 1e-12


def test_newton_noop_at_fb(state):
    m, p0 = state
    a = p0.copy()
    st = rx.newton_polish(a, m, tr.F_TH)
    assert st.converged and st.iterations == 0
    assert np.array_equal(a.q, p0.q)


def test_newton_failure_restores_state():
    m = tr.thesis_harmonic(1.0)
    p = tr.new_packing(32, 0.9, seed=1)          # random overlapping start: far from FB
    p.ensure_contacts()
    q0 = p.q.copy()
    st = rx.newton_polish(p, m, tr.F_TH, max_step=1e-3)
    assert not st.converged
    assert np.array_equal(p.q, q0)


def test_relax_to_fb_methods(state):
    m, p0 = state
    for method in ("fire", "fire+newton", "newton"):
        a = p0.copy()
        tr.step_strain(a, 1e-4)
        st = rx.relax_to_fb(a, m, tr.F_TH, method=method)
        assert st.converged and tr.residual(a, m) < tr.F_TH, (method, st)
    with pytest.raises(ValueError, match="method"):
        rx.relax_to_fb(p0.copy(), m, tr.F_TH, method="sd")
    with pytest.raises(ValueError, match="tol"):
        rx.newton_polish(p0.copy(), m, -1.0)


# --- frictionless preparation relaxer ----------------------------------------------------------

@pytest.fixture(scope="module", params=["hertz", "hooke"])
def jammed(request):
    """A frictionless FB packing at phi = 0.88 (N = 64, jammed) and its model."""
    m = tr.ContactModel(request.param)
    p = tr.prepare(64, [0.88], m, seed=3, increment=1e-2, tol_intermediate=1e-10)[0.88]
    return m, p


def test_relax_frictionless_jammed_increment(jammed):
    """One compression increment above jamming: FIRE to 1e-6 + Newton reaches F_Th, at an
    energy minimum (no state with a lower energy along +-(the lowest Hessian mode)), and in far
    fewer iterations than the thesis's FIRE alone."""
    from thesis_repro.analysis.matrices import hessian
    from thesis_repro.protocols.prepare import rescale_to
    m, p0 = jammed
    a = p0.copy()
    rescale_to(a, 0.8801)
    b = a.copy()
    st = rx.relax_frictionless(a, m, tr.F_TH, jammed=True)
    assert st.converged and st.residual < tr.F_TH, st
    assert tr.residual(a, m) < tr.F_TH
    ref = rx.relax_frictionless(b, m, tr.F_TH, method="fire")
    assert ref.converged
    assert st.method.startswith("FIRE+Newton") and st.iterations < ref.iterations, (st, ref)
    # a minimum, not a saddle: the translational Hessian on the grains with contacts has no
    # eigenvalue below -1e-10 (round-off of a matrix with entries ~ k_N xi^{1/2} ~ 0.1)
    H = hessian(a, m).toarray()
    dofs = active_dofs(a, m)
    lam = np.linalg.eigvalsh(H[np.ix_(dofs, dofs)])
    assert lam.min() > -1e-10, lam[:3]


def test_relax_frictionless_harmonic_stage_below_jamming():
    """Below jamming the harmonic FIRE stage alone gives a Hertz FB state: no overlap left."""
    from thesis_repro.protocols.prepare import rescale_to
    m = tr.ContactModel("hertz")
    p = tr.random_start(64, m, seed=4)
    rescale_to(p, 0.70)
    st = rx.relax_frictionless(p, m, tr.F_TH)
    assert st.converged and st.method == "harmonic FIRE", st
    # a Hertz FB state below jamming: every overlap below (F_Th / k_N)^{2/3} = 4.6e-10 d
    g = contact_geometry(p, m)
    assert g.xn.size == 0 or g.xn.max() < tr.F_TH ** (2 / 3)
    assert tr.residual(p, m) < tr.F_TH


def test_stiffness_dt_max_is_below_the_verlet_stability_limit(jammed):
    """The FIRE time step scaled to the contact stiffness never exceeds velocity Verlet's
    stability limit 2 / omega_max (omega_max^2 the largest eigenvalue of M^-1 H on the
    translations, dense), and is within the Gershgorin factor of it; floor and cap hold."""
    from thesis_repro.analysis.matrices import hessian
    m, p = jammed
    H = hessian(p, m).toarray()
    t = np.sort(np.concatenate([3 * np.arange(p.n), 3 * np.arange(p.n) + 1]))
    s = 1.0 / np.sqrt(np.repeat(p.mass, 2))
    w2 = np.linalg.eigvalsh(s[:, None] * H[np.ix_(t, t)] * s[None, :]).max()
    dt = rx.stiffness_dt_max(p, m, floor=1e-9, cap=1e9, safety=1.0)
    limit = 2.0 / np.sqrt(w2)
    # Gershgorin bounds omega_max^2 from above, so dt <= limit; the row-sum bound is at most
    # (1 + sqrt 2) * (largest coordination ~ 6) / (smallest eigen-share) above it: 10x is loose
    assert 0.1 * limit < dt <= limit, (dt, limit)
    assert rx.stiffness_dt_max(p, m, floor=5.0) == 5.0
    assert rx.stiffness_dt_max(p, m, floor=1e-9, cap=1e-3) == 1e-3
    with pytest.raises(ValueError, match="safety"):
        rx.stiffness_dt_max(p, m, safety=0.0)


def test_scaled_fire_reaches_the_same_criterion_in_fewer_iterations():
    """Below jamming (Hertz, phi = 0.80, overlaps of the affine step ~ 1e-4 d) FIRE with the
    stiffness-scaled dt_max and FIRE with the thesis's dt_max both reach |F| < F_Th (the
    criterion of Sec. 2.3.1, measured again here); the scaled one needs fewer iterations, because the
    Hertz stiffness k_N xi^{1/2} of the last overlaps puts the stability limit far above
    0.1 t0."""
    from thesis_repro.kernel.integrate import FireParams, fire
    from thesis_repro.protocols.prepare import rescale_to
    m = tr.ContactModel("hertz")
    p = tr.random_start(64, m, seed=4)
    rescale_to(p, 0.80)
    a, b = p.copy(), p.copy()
    st_a = rx._fire_scaled(a, m, tr.F_TH, FireParams(), 10_000_000, 50_000)
    st_b = fire(b, m, tr.F_TH, params=FireParams(), max_iter=10_000_000)
    for q, st in ((a, st_a), (b, st_b)):
        assert st.converged and tr.residual(q, m) < tr.F_TH, st
    assert st_a.iterations < st_b.iterations, (st_a, st_b)


def test_newton_frictionless_cap_keeps_progress_or_restores(jammed):
    """A cap of one Newton iteration from an increment's affine state: not converged, and the
    state is either the input (nothing gained) or one with a lower residual (progress kept for
    the FIRE that follows)."""
    from thesis_repro.protocols.prepare import rescale_to
    m, p0 = jammed
    a = p0.copy()
    rescale_to(a, 0.8810)
    q0 = a.q.copy()
    r0 = tr.residual(a, m)
    st = rx.newton_frictionless(a, m, tr.F_TH, max_iter=1)
    assert not st.converged and st.residual >= tr.F_TH
    assert np.array_equal(a.q, q0) or tr.residual(a, m) < r0


def test_relax_frictionless_bad_input(jammed):
    m, p0 = jammed
    with pytest.raises(ValueError, match="method"):
        rx.relax_frictionless(p0.copy(), m, tr.F_TH, method="newton")
    with pytest.raises(ValueError, match="switch_tol"):
        rx.relax_frictionless(p0.copy(), m, tr.F_TH, switch_tol=-1.0)
    with pytest.raises(ValueError, match="frictionless"):
        rx.relax_frictionless(p0.copy(), tr.thesis_hertz(1.0), tr.F_TH)
    with pytest.raises(ValueError, match="frictionless"):
        rx.newton_frictionless(p0.copy(), tr.thesis_hertz(1.0), tr.F_TH)


def test_ensemble_record_and_comparison_tiny():
    """relaxers.ensemble_record / compare_ensembles at a tiny scale (N = 32, two seeds, a coarse
    path): every snapshot at force balance, phi_J inside the path, identical ensembles at z = 0,
    a shifted one flagged.  This exercises the functions, not the N = 128 check of
    docs/relaxer-speed.md."""
    import copy
    m = tr.ContactModel("hertz")
    recs = {r: [rx.ensemble_record(32, m, r, s, phis=(0.86, 0.90), increment=5e-3)
                for s in (1, 2)] for r in rx.PREP_METHODS}
    for rs in recs.values():
        for rec in rs:
            assert set(rec["snaps"]) == {"0.86", "0.90"}
            assert all(s["residual"] < tr.F_TH for s in rec["snaps"].values())
            # a 32-disk packing jams between phi_ini = 0.6 and 0.90 (every seed here reaches
            # P > 0 before 0.90: finite-size phi_J of small packings scatters ~0.80-0.86)
            assert rec["phiJ"] is not None and 0.6 < rec["phiJ"] <= 0.90
            s90 = rec["snaps"]["0.90"]
            assert s90["P"] > 0 and np.isfinite(s90["G_kt1"])
    a = recs["fire"]
    same = rx.compare_ensembles(a, a)
    assert same["same"] and all(r["z"] == 0 or np.isnan(r["z"]) for r in same["rows"].values())
    # the phi = 0.90 pressures shifted by 100 of their standard errors: |z| ~ 70 > z_max = 3
    b = copy.deepcopy(a)
    se = np.std([r["snaps"]["0.90"]["P"] for r in a], ddof=1) / np.sqrt(2) + 1e-12
    for r in b:
        r["snaps"]["0.90"]["P"] += 100 * se
    diff = rx.compare_ensembles(a, b)
    assert "P@0.90" in diff["different"] and not diff["same"]
    both = rx.compare_ensembles(recs["fire"], recs["fire+newton"])
    assert np.isfinite(both["rows"]["P@0.90"]["z"]) and np.isfinite(both["rows"]["phiJ"]["z"])
    with pytest.raises(ValueError, match="ensemble"):
        rx.compare_ensembles(a[:1], a)
