"""Unit tests of thesis_repro.studies.verlet_accuracy (and of verlet_reference, verlet_errors,
verlet_orders, whose names it re-exports): the measuring instruments of Chapter 2.

They check that the references and the kernel-side step are what they claim to be, so that the
orders measured in validation/test_ch2_verlet.py measure the scheme and nothing else.
"""
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.studies import verlet_accuracy as va


@pytest.fixture(scope="module")
def systems():
    return va.standard_systems(include_variants=True)


TWO_DISK = ["hertz_normal", "hertz_tangential", "hertz_dashpot", "hooke_drag",
            "hertz_dashpot_noproj"]


@pytest.mark.parametrize("name", TWO_DISK)
def test_independent_force_law_equals_kernel(systems, name):
    """The numpy force law behind the reference equals evaluate_forces (the numba kernel) at
    perturbed states; tolerance 1e-13 relative to the force scale: both evaluate the same
    closed-form expressions in double precision (differences are a few ulp)."""
    s = systems[name]
    rng = np.random.default_rng(1)
    for _ in range(5):
        st = s.initial()
        st.q[:, :2] += 0.005 * rng.standard_normal((2, 2))
        st.q[:, 2] += 0.1 * rng.standard_normal(2)
        st.qdot += 0.1 * rng.standard_normal((2, 3))
        if st.xi.size:
            n = s._geometry(st.q)["n"]
            u = np.array([n[1], -n[0]])
            st.xi = 0.02 * rng.standard_normal() * u
            if not s.model.projection:
                st.xi += 0.003 * n
        F, _ = tr.evaluate_forces(s.packing(st), s.model, update=False, v=st.qdot)
        Fc = s.continuous_force(st.q, st.qdot, st.xi)
        scale = np.abs(Fc).max()
        assert np.abs(F - Fc).max() <= 1e-13 * scale, (F, Fc)


@pytest.mark.parametrize("name", ["hertz_tangential", "hertz_dashpot", "hooke_drag"])
def test_kernel_step_reproduces_velocity_verlet(systems, name):
    """kernel_step with the fresh acceleration is the first step of velocity_verlet: same
    arithmetic, so equal to a few ulp (tolerance 1e-15 absolute on states of order 1)."""
    s = systems[name]
    s0 = s.initial()
    for dt in (0.05, 1e-3):
        a = s.integrate(s0, dt, 1)
        b = s.integrate(s0, dt, 1, acc0=s.acceleration(s0))
        for x, y in ((a.q, b.q), (a.qdot, b.qdot), (a.xi, b.xi)):
            assert np.abs(x - y).max() <= 1e-15


def test_oscillator_exact_solution_solves_ode():
    """Second central difference of the exact solution equals -omega^2 x - gamma v
    (truncation error h^2 x''''/12 ~ 1e-7 with h = 1e-3, plus round-off eps/h^2 ~ 2e-10)."""
    osc = va.Oscillator(1.3, 0.7, 0.8, -0.2)
    h = 1e-3
    for t in (-0.3, 0.0, 1.7):
        xm, x0, xp = (osc.reference(t + k * h).q[0] for k in (-1, 0, 1))
        st = osc.reference(t)
        acc = (xp - 2 * x0 + xm) / h**2
        assert abs(acc - osc.acceleration(st)[0]) < 1e-6
        assert abs((xp - xm) / (2 * h) - st.qdot[0]) < 1e-6
    s0 = osc.reference(0.0)
    assert s0.q[0] == 0.8 and abs(s0.qdot[0] + 0.2) < 1e-15


def test_reference_conserves_energy_hertz_normal(systems):
    """solve_ivp reference of the conservative Hertz contact conserves
    E = sum m v^2/2 + (2/5) xi^{5/2} to 1e-12 over T = 1 (the rtol = atol = 1e-13 request; the
    bound justifies GLOBAL_FLOOR = 1e-11)."""
    s = systems["hertz_normal"]

    def energy(st):
        kin = 0.5 * np.sum(s.gmass * st.qdot**2)
        xn = s._geometry(st.q)["xn"]
        return kin + 0.4 * xn**2.5

    assert abs(energy(s.reference(1.0)) - energy(s.initial())) < 1e-12


def test_reference_keeps_projected_history_tangent(systems):
    """With projection the ODE d xi/dt = v_T - (xi . dn/dt) n keeps xi . n = 0 (to the solver
    tolerance ~1e-13) and |xi| changes only through v_T . u."""
    s = systems["hertz_dashpot"]
    st = s.reference(1.0)
    n = s._geometry(st.q)["n"]
    assert abs(st.xi @ n) < 1e-12


def test_reference_is_time_reversible_conservative(systems):
    """Backward then forward reference returns to the start (rtol 1e-13 solver; 1e-11 bound)."""
    s = systems["hertz_tangential"]
    back = s.reference(-0.2)
    s2 = va.TwoDiskContact(s.model, back.q, back.qdot, back.xi, s.diam)
    fwd = s2.reference(0.2)
    e = va.state_errors(fwd, s.initial())
    assert max(e) < 1e-11, e


def test_verlet_1dof_matches_closed_form_one_step():
    """One step of Eqs. (2.42)-(2.44) by hand for the damped oscillator."""
    osc = va.Oscillator(1.0, 0.5, 1.0, 0.5)
    dt = 0.1
    s = osc.integrate(osc.initial(), dt, 1)
    a0 = -1.0 - 0.25
    Q = 0.5 + 0.5 * dt * a0
    x1 = 1.0 + dt * Q
    a1 = -x1 - 0.5 * Q
    assert s.q[0] == pytest.approx(x1, abs=1e-15)
    assert s.qdot[0] == pytest.approx(Q + 0.5 * dt * a1, abs=1e-15)


def test_fit_order_recovers_power_law():
    """Exact power law C dt^p: slope p to round-off; noise-free so stderr ~ 0."""
    dt = np.geomspace(0.1, 1e-4, 12)
    f = va.fit_order(dt, 0.3 * dt**2.5)
    assert abs(f.slope - 2.5) < 1e-12 and f.stderr < 1e-12
    assert f.prefactor == pytest.approx(0.3, rel=1e-10)
    # points under the floor and above dt_max are excluded
    err = 0.3 * dt**3
    err[-3:] = 1e-20
    f = va.fit_order(dt, err, floor=1e-15, dt_max=0.05)
    assert f.n == 12 - 3 - 2 and abs(f.slope - 3) < 1e-12


def test_contact_opening_is_refused(systems):
    """The reference refuses to integrate through a contact opening (non-smooth force)."""
    s = systems["hertz_normal"]
    st = s.initial()
    st.qdot[0, :2] = 3.0 * s._geometry(st.q)["n"]   # fast separation
    s2 = va.TwoDiskContact(s.model, st.q, st.qdot, None, s.diam)
    with pytest.raises(ValueError, match="contact opens"):
        s2.reference(1.0)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="gamma"):
        va.Oscillator(1.0, 2.5)
    with pytest.raises(ValueError, match="omega"):
        va.Oscillator(0.0)
    with pytest.raises(ValueError, match="dts"):
        va.local_errors(va.Oscillator(), [0.1, -1.0])
    with pytest.raises(ValueError, match="convention"):
        va.local_errors(va.Oscillator(), [0.1], convention="other")
    with pytest.raises(ValueError, match="t_final"):
        va.global_errors(va.Oscillator(), 0.0)
    with pytest.raises(ValueError, match="at least 3"):
        va.fit_order([0.1, 0.01], [1e-3, 1e-5])
    diam, q0, v0, xi0 = va.default_two_disk_state()
    with pytest.raises(ValueError, match="mu"):
        va.TwoDiskContact(tr.ContactModel(kt=1.0, mu=0.5), q0, v0, xi0, diam)
    with pytest.raises(ValueError, match="L must exceed"):
        va.TwoDiskContact(tr.ContactModel(), q0, v0, None, diam, L=1.5)
    far = q0.copy()
    far[0, :2] *= 3
    with pytest.raises(ValueError, match="overlap"):
        va.TwoDiskContact(tr.ContactModel(), far, v0, None, diam)
    with pytest.raises(ValueError, match="tangent"):
        va.TwoDiskContact(tr.ContactModel(kt=1.0), q0, v0, np.array([0.0, 0.01]) + 0.0 * xi0
                          + np.array([0.01, 0.0]), diam)


def test_parts_are_reexported_and_old_records_decode():
    """Every public name of the three parts is the same object under verlet_accuracy, and a
    stored value that names a class by its former home (thesis_repro.studies.verlet_accuracy:OrderFit,
    as records of the Chapter 2 study written before the split do) still decodes."""
    from thesis_repro.studies import verlet_errors, verlet_orders, verlet_reference
    from thesis_repro.store.cached import decode, encode
    for mod in (verlet_reference, verlet_errors, verlet_orders):
        for name in mod.__all__:
            assert getattr(va, name) is getattr(mod, name), (mod.__name__, name)
    dt = np.geomspace(1e-1, 1e-3, 6)
    fit = va.fit_order(dt, dt ** 3 * (1 + dt))        # 6 points: finite half slopes
    arrays, tree = encode(fit)
    assert tree["__dataclass__"] == "thesis_repro.studies.verlet_orders:OrderFit"
    tree["__dataclass__"] = "thesis_repro.studies.verlet_accuracy:OrderFit"
    assert decode(tree, arrays) == fit


def test_chapter2_grid_is_the_same_on_every_cpu():
    """The paper-scale grid enters the key of the shipped ch2_verlet record, so it must not
    depend on numpy's SIMD dispatch: np.geomspace gives 0.021544346900318843 for the sixth step on
    an AVX-512 CPU and ...846 elsewhere.  log_grid uses the C library's pow on every CPU; its
    values equal the grid stored in the shipped record (computed on a CPU without AVX-512) and
    Python's own 10 ** x on numpy's exponents."""
    import json
    from pathlib import Path
    from thesis_repro.studies.scales import log_grid
    g = log_grid(0.1, 1e-5, 31)
    exps = np.linspace(math.log10(0.1), math.log10(1e-5), 31)
    assert g[1:-1].tolist() == [10.0 ** float(e) for e in exps[1:-1]]
    assert (g[0], g[-1]) == (0.1, 1e-5)
    rec = Path(__file__).resolve().parents[1] / "paper" / "results" / "ch2_verlet"
    stored = [json.loads(f.read_text())["params"]["grids"] for f in rec.glob("*.json")]
    grids = va.scale_grids("paper")
    assert any(s["local_dts"] == grids["local_dts"].tolist()
               and s["nsteps"] == np.asarray(grids["nsteps"]).tolist() for s in stored)
    assert log_grid(0.1, 1e-5, 1).tolist() == np.geomspace(0.1, 1e-5, 1).tolist() == [0.1]
    with pytest.raises(ValueError, match="num >= 1"):
        log_grid(0.1, 1e-5, 0)
