"""Bad input at every public boundary: each case asserts the exact outcome.

Three outcomes are allowed, and each case names which: a ``ValueError`` (or the CLI's one line
with exit code 2) whose message names the argument, a warning or status that says what went
wrong, or a correct result (checked against a fact, not against the code's own output).  No case
may return a wrong number silently, raise an unrelated exception, print a traceback or hang.

Everything runs on tiny packings (N <= 16) and the CLI in-process through ``cli.main``.
"""
from __future__ import annotations

import json
import math
import os
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from thesis_repro.analysis import matrices, modes, rigidity
from thesis_repro.protocols import shear
from thesis_repro.analysis.contacts import contact_geometry
from thesis_repro.analysis.matrices import hessian
from thesis_repro.kernel.integrate import FireParams, evaluate_forces, fire, velocity_verlet
from thesis_repro.kernel.model import ContactModel, thesis_harmonic, thesis_hertz
from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing, bidisperse_diameters, box_side, new_packing
from thesis_repro.protocols.prepare import relax_damped, rescale_to, step_strain
from thesis_repro.protocols.relax import newton_polish, relax_to_fb
from thesis_repro.store.records import (
    CorruptRecordWarning, NotComputedError, Store, canonical, unit_key)
from thesis_repro.store.sweep import grid, make_executor, run_sweep

MODEL = thesis_harmonic(1.0)            # Hooke normal, linear tangential spring, drag


@pytest.fixture(scope="module")
def fb():
    """A force-balanced frictionless packing at phi = 0.9 > phi_J ~ 0.84 (jammed), N = 16."""
    p = new_packing(16, 0.9, seed=1)
    st = fire(p, MODEL.frictionless(), 1e-12)
    assert st.converged
    return p


def spoil(p, attr, index, value):
    """Copy of ``p`` with one entry of ``attr`` replaced after construction (the read-only
    per-grain constants diam, mass, inertia by assigning an edited copy, which the packing
    checks at the assignment)."""
    q = p.copy()
    if index is None:
        setattr(q, attr, value)
    elif attr in ("diam", "mass", "inertia"):
        a = getattr(q, attr).copy()
        a[index] = value
        setattr(q, attr, a)
    else:
        getattr(q, attr)[index] = value
    return q


# --------------------------------------------------------------------------------------------
# construction
# --------------------------------------------------------------------------------------------
def _packing(**over):
    n = 4
    d = bidisperse_diameters(n)
    kw = dict(q=np.zeros((n, 3)) + np.arange(n)[:, None], v=np.zeros((n, 3)), diam=d,
              mass=d**2, inertia=d**4 / 8, L=5.0)
    kw.update(over)
    return Packing(**kw)


@pytest.mark.parametrize("over, match", [
    (dict(q=np.zeros((4, 2))), r"q must have shape \(N, 3\)"),
    (dict(q=np.zeros(12)), r"q must have shape \(N, 3\)"),
    (dict(v=np.zeros((3, 3))), r"v must have shape \(4, 3\)"),
    (dict(diam=np.ones(3)), r"diam must have shape \(4,\)"),
    (dict(diam=np.array([1.0, 1.0, -0.7, 0.7])), r"diam\[2\] is -0.7"),
    (dict(mass=np.array([1.0, 0.0, 1.0, 1.0])), r"mass\[1\] is 0.0"),
    (dict(inertia=np.array([1.0, np.nan, 1.0, 1.0])), r"inertia\[1\] is nan"),
    (dict(q=np.array([[0, 0, 0], [1, 1, 0], [2, np.inf, 0], [3, 3, 0.0]])), r"q\[2, 1\] is inf"),
    (dict(v=np.full((4, 3), np.nan)), r"v\[0, 0\] is nan"),
    (dict(L=0.0), r"L must be finite and > 0"),
    (dict(L=-2.0), r"L must be finite and > 0"),
    (dict(L=math.inf), r"L must be finite"),
    (dict(gamma=math.nan), r"gamma must be finite"),
    (dict(L="wide"), r"L must be a real number"),
    (dict(gamma=None), r"gamma must be a real number"),
])
def test_packing_construction(over, match):
    with pytest.raises(ValueError, match=match):
        _packing(**over)


@pytest.mark.parametrize("attr", ["diam", "mass", "inertia"])
def test_packing_constants_read_only(fb, attr):
    """An in-place edit of a per-grain constant is refused and leaves it unchanged; an assigned
    array is copied (a later edit of the caller's array does not reach the packing); copies,
    pickles and deep copies keep the constants read-only."""
    import copy
    import pickle
    p = fb.copy()
    before = getattr(p, attr).copy()
    with pytest.raises(ValueError, match=r"read-only"):
        getattr(p, attr)[3] = np.nan
    with pytest.raises(ValueError, match=r"read-only"):
        getattr(p, attr)[:] *= 2.0
    np.testing.assert_array_equal(getattr(p, attr), before)
    new = before * 1.5
    setattr(p, attr, new)
    new[0] = np.nan
    assert new.flags.writeable and np.isfinite(getattr(p, attr)).all()
    for q in (p.copy(), pickle.loads(pickle.dumps(p)), copy.deepcopy(p), copy.copy(p)):
        assert not getattr(q, attr).flags.writeable
        np.testing.assert_array_equal(getattr(q, attr), before * 1.5)
    with pytest.raises(ValueError, match=rf"packing\.{attr} must have shape \(N,\)"):
        setattr(p, attr, np.ones((16, 2)))


def test_packing_numeric_strings_are_numbers():
    """Correct result: L = "5" is the number 5 (float("5")), stored as a float."""
    p = _packing(L="5", gamma="0.25")
    assert p.L == 5.0 and p.gamma == 0.25 and p.offset == 1.25


@pytest.mark.parametrize("call, match", [
    (lambda: new_packing(15, 0.9), r"N must be even"),
    (lambda: new_packing(0, 0.9), r"N must be >= 2"),
    (lambda: new_packing(16.0, 0.9), r"N must be an integer"),
    (lambda: new_packing(True, 0.9), r"N must be an integer"),
    (lambda: new_packing(16, 1.0), r"phi must lie in \(0, 1\)"),
    (lambda: new_packing(16, 0.0), r"phi must lie in \(0, 1\)"),
    (lambda: new_packing(16, math.nan), r"phi must lie in \(0, 1\)"),
    (lambda: new_packing(16, "dense"), r"phi must be a number"),
    (lambda: box_side(np.ones(4), -0.5), r"phi must lie in \(0, 1\)"),
    (lambda: new_packing(16, 0.9, skin=-0.1), r"skin"),
])
def test_new_packing(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_new_packing_correct_phi():
    """Correct result: the box side gives the requested area fraction (to round-off)."""
    p = new_packing(16, 0.85, seed=3)
    assert abs(p.phi - 0.85) < 1e-14 and p.n == 16


def test_rescale_to_bad_phi(fb):
    with pytest.raises(ValueError, match=r"phi_new must lie in \(0, 1\)"):
        rescale_to(fb.copy(), 1.2)


# --------------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    (dict(normal="lj"), r"normal must be one of"),
    (dict(kn=0.0), r"kn must be > 0"),
    (dict(kn=-1.0), r"kn must be >= 0"),
    (dict(kn=math.inf), r"kn must be finite"),
    (dict(kt=-1e-3), r"kt .* must be >= 0"),
    (dict(kt=math.nan), r"kt .* must be finite"),
    (dict(kt="big"), r"kt .* must be a real number"),
    (dict(kt=1.0, tangential="cubic"), r"tangential must be one of"),
    (dict(mu=-0.5), r"mu must be >= 0"),
    (dict(mu=math.nan), r"mu must be finite"),
    (dict(damping="viscous"), r"damping must be one of"),
    (dict(damping="drag", eta=math.inf), r"eta must be finite"),
    (dict(damping="drag", eta=-1.0), r"eta must be >= 0"),
])
def test_contact_model(kw, match):
    with pytest.raises(ValueError, match=match):
        ContactModel(**kw)


def test_model_with_revalidates():
    with pytest.raises(ValueError, match=r"kn must be > 0"):
        thesis_hertz(1e-3).with_(kn=0.0)


def test_model_mu_inf_is_no_slip():
    """Correct result: mu = inf is the no-slip model, which compiles no Coulomb branch."""
    m = ContactModel(kt=1.0, mu=math.inf)
    assert m.static_key[4] is False and m.params()[2] == 0.0


# --------------------------------------------------------------------------------------------
# forces
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("attr, index, value, match", [
    ("q", (3, 0), np.nan, r"packing\.q\[3, 0\] is nan"),
    ("q", (5, 1), np.inf, r"packing\.q\[5, 1\] is inf"),
    ("q", (7, 2), -np.inf, r"packing\.q\[7, 2\] is -inf"),
    ("v", (2, 0), np.nan, r"packing\.v\[2, 0\] is nan"),
    ("diam", 4, np.nan, r"packing\.diam\[4\] is nan"),
    ("diam", 4, 0.0, r"packing\.diam\[4\] is 0\.0: diam must be > 0"),
    ("mass", 1, -1.0, r"packing\.mass\[1\] is -1\.0"),
    ("inertia", 0, np.inf, r"packing\.inertia\[0\] is inf"),
    ("gamma", None, np.nan, r"packing\.gamma must be finite"),
    ("gamma", None, np.inf, r"packing\.gamma must be finite"),
    ("L", None, np.nan, r"packing\.L must be finite and > 0"),
    ("L", None, -3.0, r"packing\.L must be finite and > 0"),
])
def test_forces_non_finite_state(fb, attr, index, value, match):
    """A state spoiled after construction: the kernel would drop the grain silently (a
    spoilt diam, mass or inertia is refused already at its assignment)."""
    with pytest.raises(ValueError, match=match):
        evaluate_forces(spoil(fb, attr, index, value), MODEL)


def _live(fb):
    """Copy of ``fb`` whose touching pairs carry a live tangential history (one evaluation with
    ``update=True`` under the frictional MODEL), and the index of the first such pair."""
    p = fb.copy()
    evaluate_forces(p, MODEL, update=True)
    live = np.flatnonzero(p.contacts.touch)
    assert live.size and np.all(p.contacts.xi == 0.0)
    return p, int(live[0])


@pytest.mark.parametrize("update", [False, True])
def test_forces_nan_history(fb, update):
    """A non-finite history of a touching pair: the kernel reads it, so the call is refused."""
    p, k = _live(fb)
    p.contacts.xi[k, 1] = np.nan
    with pytest.raises(ValueError, match=rf"packing\.contacts\.xi\[{k}, 1\] is nan"):
        evaluate_forces(p, MODEL, update=update)


def test_forces_history_scanned_before_it_is_written(fb):
    """With ``update=True`` the history is scanned before the kernel writes it (also that of
    pairs out of contact), so a refused call leaves the state as it was."""
    p = fb.copy()
    p.ensure_contacts()
    k = int(np.flatnonzero(p.contacts.touch == 0)[0])
    p.contacts.xi[k, 0] = np.inf
    xi, touch = p.contacts.xi.copy(), p.contacts.touch.copy()
    with pytest.raises(ValueError, match=rf"packing\.contacts\.xi\[{k}, 0\] is inf"):
        evaluate_forces(p, MODEL, update=True)
    assert np.array_equal(p.contacts.xi, xi) and np.array_equal(p.contacts.touch, touch)


def test_forces_history_of_open_pair_not_read(fb):
    """Correct result: with ``update=False`` the history of a pair without live contact is not
    read by the kernel (it restarts from zero when the pair touches), so its value does not
    change the force; the integrators, which carry the history on, refuse it."""
    p = fb.copy()
    F0, obs0 = evaluate_forces(p, MODEL)
    k = int(np.flatnonzero(p.contacts.touch == 0)[0])
    p.contacts.xi[k] = np.nan
    F, obs = evaluate_forces(p, MODEL)
    assert np.array_equal(F, F0) and obs == obs0
    with pytest.raises(ValueError, match=rf"packing\.contacts\.xi\[{k}, 0\] is nan"):
        velocity_verlet(p, MODEL, 0.01, 1)
    with pytest.raises(ValueError, match=rf"packing\.contacts\.xi\[{k}, 0\] is nan"):
        fire(p, MODEL, 1e-10)


@pytest.mark.parametrize("index, value", [((3, 0), np.nan), ((5, 1), np.inf), ((6, 0), -np.inf),
                                          ((2, 2), np.nan), ((7, 2), np.inf), ((15, 1), np.nan)])
@pytest.mark.parametrize("built", [True, False], ids=["list-built", "first-call"])
def test_forces_non_finite_q(fb, index, value, built):
    """A non-finite coordinate (x, y or the rotation l) is refused whether or not the neighbour
    list exists: on the first call by the whole guard, afterwards through the skin test, which
    sends a non-finite displacement down the rebuild path and the whole guard."""
    p = fb.copy()
    if built:
        evaluate_forces(p, MODEL)
        assert p.contacts.qref is not None
    else:
        p.contacts = Contacts(p.contacts.skin)
    p.q[index] = value
    nbuild = p.contacts.nbuild
    with pytest.raises(ValueError, match=rf"packing\.q\[{index[0]}, {index[1]}\] is {value}"):
        evaluate_forces(p, MODEL)
    assert p.contacts.nbuild == nbuild                  # refused before any rebuild


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_forces_non_finite_gamma_after_build(fb, value):
    p = fb.copy()
    evaluate_forces(p, MODEL)
    p.gamma = value
    with pytest.raises(ValueError, match=r"packing\.gamma must be finite"):
        evaluate_forces(p, MODEL)


def test_forces_non_finite_reference_positions_rebuild(fb):
    """Correct result: a neighbour list whose reference positions are not finite (left by a run
    that diverged) is rebuilt, not trusted, and the force is that of a fresh list."""
    p = fb.copy()
    F0, obs0 = evaluate_forces(p, MODEL)
    p.contacts.qref[4, 1] = np.nan
    F, obs = evaluate_forces(p, MODEL)
    assert np.isfinite(p.contacts.qref).all()
    assert np.array_equal(F, F0) and obs == obs0


DASHPOT = thesis_hertz(1.0)                           # contact dashpots: v of touching pairs
STATIC = thesis_harmonic(1.0, damping="none")       # no velocity-dependent force


@pytest.mark.parametrize("model", [MODEL, DASHPOT], ids=["drag", "dashpot"])
@pytest.mark.parametrize("update", [False, True])
@pytest.mark.parametrize("a, value", [(0, np.nan), (1, np.inf), (2, -np.inf)])
def test_forces_non_finite_v_read(fb, model, update, a, value):
    """A model with drag or dashpots reads v: a non-finite entry on a grain in contact is
    refused, with or without ``update``, and a refused update leaves the history as it was."""
    p = fb.copy()
    p.ensure_contacts()
    i = int(p.contacts.pi[0])
    p.v[i, a] = value
    xi = p.contacts.xi.copy()
    with pytest.raises(ValueError, match=rf"packing\.v\[{i}, {a}\] is {value}"):
        evaluate_forces(p, model, update=update)
    assert np.array_equal(p.contacts.xi, xi)


def _pair_and_loner():
    """Two touching grains and one far from both (N = 4 with a fourth far away too)."""
    d = np.array([1.0, 1.0, 1.0, 1.0])
    q = np.array([[1.0, 1.0, 0.0], [1.9, 1.0, 0.0], [5.0, 5.0, 0.0], [5.0, 8.0, 0.0]])
    return Packing(q, np.zeros((4, 3)), d, d**2, d**4 / 8, 10.0)


@pytest.mark.parametrize("model, grain", [(STATIC, 0), (DASHPOT, 2)],
                         ids=["no-velocity-force", "dashpot-isolated-grain"])
def test_forces_v_not_read(model, grain):
    """Correct result: a velocity the kernel does not read (a model without dashpots or drag;
    with dashpots, a grain without contacts) does not change the force, and is not refused
    there; velocity Verlet, FIRE and (for a dissipative model) damped relaxation check v at
    their entry and refuse it."""
    p = _pair_and_loner()
    F0, obs0 = evaluate_forces(p, model)
    assert obs0["contacts"] == 1
    p.v[grain, 1] = np.nan
    F, obs = evaluate_forces(p, model)
    assert np.array_equal(F, F0) and obs == obs0
    relaxers = [lambda s: velocity_verlet(s, model, 0.01, 3), lambda s: fire(s, model, 1e-10)]
    if model.velocity_dependent:                    # relax_damped needs a dissipative model
        relaxers.append(lambda s: relax_damped(s, model, 1e-10))
    for relax in relaxers:
        s = _pair_and_loner()
        s.v[grain, 1] = np.nan
        with pytest.raises(ValueError, match=rf"packing\.v\[{grain}, 1\] is nan"):
            relax(s)


def test_forces_nan_v_with_coincident_grains_names_v(fb):
    """Both a NaN velocity (read by the drag) and coincident grains: the array is named."""
    p = fb.copy()
    p.ensure_contacts()
    p.q[1, :2] = p.q[0, :2]
    p.v[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"packing\.v\[3, 2\] is nan"):
        evaluate_forces(p, MODEL)


def test_forces_coincident_grains(fb):
    p = fb.copy()
    p.q[1, :2] = p.q[0, :2]
    with pytest.raises(ValueError, match=r"grains 0 and 1 of the packing coincide"):
        evaluate_forces(p, MODEL)


def _through_image(fb):
    p = fb.copy()
    p.q[1, :2] = p.q[0, :2] + np.array([p.L, 0.0])     # r_ij = round-off of x + L - x - L
    return p


def test_forces_coincident_through_image(fb):
    """Coincident through the periodic image, r_ij ~ eps L > 0: the kernel (which does not check)
    gives the full-overlap Hooke repulsion |f| = k_N (d_0 + d_1)/2 = 1 k_N d along a round-off
    normal (a state a relaxation resolves); the other pairs' forces are unaffected."""
    p = _through_image(fb)
    F, _ = evaluate_forces(p, MODEL)
    c = p.contacts
    assert np.any((c.pi == 0) & (c.pj == 1))
    assert abs(np.hypot(*F[0, :2]) - 1.0) < 0.2        # plus the other contacts of grain 0 (<0.2)


def test_matrices_refuse_nearly_coincident(fb):
    """The matrix assemblies divide by r_ij: nearly coincident grains are refused by name."""
    with pytest.raises(ValueError, match=r"grains 0 and 1 of the packing (nearly )?coincide"):
        matrices.jacobian(_through_image(fb), MODEL)


@pytest.mark.parametrize("kw, match", [
    (dict(v=np.zeros((3, 3))), r"v and dq must have shape \(16, 3\)"),
    (dict(dq=np.full((16, 3), np.nan)), r"dq\[0, 0\] is nan"),
    (dict(v=np.where(np.arange(48).reshape(16, 3) == 7, np.inf, 0.0)), r"v\[2, 1\] is inf"),
    (dict(dq=np.zeros((16, 2))), r"v and dq must have shape \(16, 3\)"),
    (dict(gamma_dot=math.nan), r"gamma_dot must be finite"),
    (dict(doffset=math.inf), r"doffset must be finite"),
])
def test_forces_bad_arguments(fb, kw, match):
    with pytest.raises(ValueError, match=match):
        evaluate_forces(fb.copy(), MODEL, **kw)


def test_forces_model_type(fb):
    with pytest.raises(ValueError, match=r"model must be a ContactModel"):
        evaluate_forces(fb.copy(), "hooke")


def test_forces_not_a_packing():
    with pytest.raises(ValueError, match=r"packing must be a Packing, got ndarray"):
        evaluate_forces(np.zeros((4, 3)), MODEL)


def test_forces_isolated_grain_is_zero():
    """Correct result: two grains far apart feel no force, have no contact, zero energy."""
    d = bidisperse_diameters(2)
    p = Packing(np.array([[1.0, 1.0, 0], [5.0, 5.0, 0]]), np.zeros((2, 3)), d, d**2, d**4 / 8,
                10.0)
    F, obs = evaluate_forces(p, MODEL)
    assert np.all(F == 0.0) and obs["contacts"] == 0 and obs["energy"] == 0.0


def test_forces_balanced_state_sums_to_zero(fb):
    """Correct result: Newton's third law, sum_i F_i = 0 to round-off (~1e-15 per pair)."""
    F, _ = evaluate_forces(fb.copy(), MODEL)
    assert np.abs(F[:, :2].sum(axis=0)).max() < 1e-13


# --------------------------------------------------------------------------------------------
# relaxers and integrators
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("call, match", [
    (lambda p: fire(p, MODEL, 0.0), r"tol must be finite and > 0"),
    (lambda p: fire(p, MODEL, math.nan), r"tol must be finite and > 0"),
    (lambda p: fire(p, MODEL, 1e-10, max_iter=-1), r"max_iter must be an integer >= 0"),
    (lambda p: fire(p, MODEL, 1e-10, max_iter=1.5), r"max_iter must be an integer"),
    (lambda p: relax_damped(p, MODEL, tol=-1.0), r"tol must be finite and > 0"),
    (lambda p: relax_damped(p, MODEL, dt=0.0), r"dt must be finite and > 0"),
    (lambda p: relax_damped(p, MODEL.frictionless()), r"needs a dissipative model"),
    (lambda p: relax_to_fb(p, MODEL, 1e-10, method="bfgs"), r"method must be one of"),
    (lambda p: relax_to_fb(p, MODEL, -1.0), r"tol must be finite and > 0"),
    (lambda p: newton_polish(p, MODEL, 1e-10, max_iter=0), r"max_iter must be an integer >= 1"),
    (lambda p: velocity_verlet(p, MODEL, -0.01, 10), r"dt must be finite and > 0"),
    (lambda p: velocity_verlet(p, MODEL, 0.01, -1), r"nsteps must be an integer >= 0"),
    (lambda p: velocity_verlet(p, MODEL, 0.01, 1, gamma_dot=math.inf), r"gamma_dot must be "
                                                                          r"finite"),
    (lambda p: step_strain(p, math.nan), r"dgamma must be finite"),
    (lambda p: relax_to_fb(p, MODEL, 1e-10, switch_tol=math.nan), r"switch_tol must be finite"),
    (lambda p: fire(p, MODEL, 1e-10, params="thesis"), r"params must be a FireParams"),
    (lambda p: step_strain(p, "0.1"), None),                    # a numeric string is a number
])
def test_relaxer_arguments(fb, call, match):
    p = fb.copy()
    if match is None:
        call(p)
        assert abs(p.gamma - 0.1) < 1e-15
        return
    with pytest.raises(ValueError, match=match):
        call(p)


@pytest.mark.parametrize("kw, match", [
    (dict(dt_max=0.0), r"dt_max must be finite and > 0"),
    (dict(dt_ini=math.nan), r"dt_ini must be finite and > 0"),
    (dict(f_dec=1.5), r"FIRE parameters out of range"),
    (dict(chi_start=0.0), r"FIRE parameters out of range"),
])
def test_fire_params(kw, match):
    with pytest.raises(ValueError, match=match):
        FireParams(**kw)


@pytest.mark.parametrize("relax", [
    lambda p: fire(p, MODEL, 1e-10),
    lambda p: relax_damped(p, MODEL, 1e-10),
    lambda p: relax_to_fb(p, MODEL, 1e-10),
    lambda p: newton_polish(p, MODEL, 1e-10),
    lambda p: velocity_verlet(p, MODEL, 0.01, 5),
], ids=["fire", "damped", "fire+newton", "newton", "verlet"])
@pytest.mark.parametrize("spoilt", ["nan", "coincident"])
def test_relaxers_name_the_real_cause(fb, relax, spoilt):
    """A relaxer given a non-finite state or coincident grains names that, not a parameter."""
    p = fb.copy()
    if spoilt == "nan":
        p.q[6, 0] = np.nan
        match = r"packing\.q\[6, 0\] is nan"
    else:
        p.q[3, :2] = p.q[2, :2]
        match = r"grains 2 and 3 of the packing coincide"
    with pytest.raises(ValueError, match=match):
        relax(p)


def test_fire_unstable_dt_blames_dt_max(fb):
    """A finite state and k_T/k_N = 100, whose tangential springs put 2/omega_max below the
    thesis's dt_max = 0.1 t0: FIRE blows up (grains may even meet at r = 0 on the way) and the
    error names dt_max, the real cause, not the coincidence it produced."""
    p = fb.copy()
    step_strain(p, 1e-3)
    with pytest.raises(FloatingPointError, match=r"dt_max = 0.1 t0 is above the stability"):
        fire(p, thesis_harmonic(100.0), 1e-10)


@pytest.mark.parametrize("dt", [3.0, 50.0])
def test_damped_unstable_dt_blames_dt(fb, dt):
    """Damped dynamics with dt above the explicit limit 2/omega_max (omega_max ~ 2 t0^-1 for
    k_N = m = 1): the error names dt, the real cause, instead of a NaN residual or status."""
    p = fb.copy()
    step_strain(p, 1e-3)
    with pytest.raises(FloatingPointError, match=rf"dt = {dt} t0 is above the stability limit"):
        relax_damped(p, MODEL, 1e-10, dt=dt, max_steps=10_000)


def test_fire_cap_reports_status(fb):
    """Warning-with-status outcome: the iteration cap gives converged=False and the residual."""
    p = fb.copy()
    p.q[:, :2] += 0.05 * np.random.default_rng(1).standard_normal((16, 2))
    st = fire(p, MODEL.frictionless(), 1e-14, max_iter=3)
    assert not st.converged and st.iterations == 3 and st.residual > 1e-14
    with pytest.raises(RuntimeError, match=r"FIRE did not converge: residual"):
        st.raise_if_failed()


# --------------------------------------------------------------------------------------------
# matrices
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("build", [
    lambda p: matrices.jacobian(p, MODEL),
    lambda p: matrices.effective_hessian(p, MODEL),
    lambda p: contact_geometry(p, MODEL),
    lambda p: hessian(p, MODEL),
    lambda p: contact_geometry(p),
    lambda p: rigidity.derivatives(p, MODEL),
], ids=["jacobian", "effective_hessian", "contact_geometry", "hessian", "geometry_only",
        "derivatives"])
@pytest.mark.parametrize("spoilt", ["nan", "coincident"])
def test_matrices_guard_state(fb, build, spoilt):
    p = fb.copy()
    if spoilt == "nan":
        p.q[9, 1] = np.inf
        match = r"packing\.q\[9, 1\] is inf"
    else:
        p.q[5, :2] = p.q[4, :2]
        match = r"grains 4 and 5 of the packing coincide"
    with pytest.raises(ValueError, match=match):
        build(p)


def test_contact_geometry_bad_floor(fb):
    with pytest.raises(ValueError, match=r"xn_floor must be finite and > 0"):
        contact_geometry(fb.copy(), MODEL, xn_floor=-1e-12)


def test_hessian_symmetric(fb):
    """Correct result: the Hessian of a conservative model is symmetric (to round-off)."""
    H = hessian(fb.copy(), MODEL)
    assert abs(H - H.T).max() <= 1e-14 * abs(H).max()


# --------------------------------------------------------------------------------------------
# spectra
# --------------------------------------------------------------------------------------------
def _spd(n=6):
    a = np.random.default_rng(2).standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


@pytest.mark.parametrize("J, mass, match", [
    (np.zeros((6, 5)), None, r"J must be a square matrix"),
    (np.zeros(6), None, r"J must be a square matrix|2-d"),
    (np.where(np.eye(6) > 0, np.nan, 0.0), None, r"J\[0, 0\] is nan"),
    (sp.csr_matrix(np.diag([1, 2, np.inf, 4, 5, 6.0])), None, r"J\[2, 2\] is inf"),
    (_spd(), np.ones(5), r"mass must have 6 entries"),
    (_spd(), np.array([1, 1, 0, 1, 1, 1.0]), r"mass\[2\] is 0\.0: mass must be > 0"),
    (_spd(), np.array([1, 1, np.nan, 1, 1, 1.0]), r"mass\[2\] is nan"),
])
def test_eigenmodes_bad(J, mass, match):
    with pytest.raises(ValueError, match=match):
        modes.eigenmodes(J, mass)


def test_eigenmodes_correct():
    """Correct result: eigenvalues of diag(1..6) with unit masses are 1..6 (eigh exact)."""
    m = modes.eigenmodes(np.diag(np.arange(1.0, 7.0)), np.ones(6))
    assert np.allclose(np.sort(np.real(m.lam)), np.arange(1.0, 7.0), rtol=0, atol=1e-13)


def test_spectrum_nan_matrix():
    J = _spd(6)
    J[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"J\[1, 4\] is nan"):
        modes.spectrum(J, np.ones(6))


@pytest.mark.parametrize("call, match", [
    (lambda: modes.density_of_states(np.ones(3), 0), r"n_modes must be > 0"),
    (lambda: modes.participation_ratio(np.ones((4, 2))), r"R must have 3N rows"),
    (lambda: modes.participation_fractions(np.ones(6)), r"R must have 3N rows"),
    (lambda: modes.binned_average([np.ones(3)], [np.ones(2)]), r"matching shapes"),
    (lambda: modes.density_of_states(np.ones(3), 3, [2.0, 1.0, 3.0]), r"edges must be a 1-d, "
                                                                       r"strictly increasing"),
    (lambda: modes.binned_average(np.ones(3), np.ones(3), [0.0, np.nan]), r"edges\[1\] is nan"),
    (lambda: modes.participation_ratio(np.full((6, 2), np.nan)), r"R\[0, 0\] is nan"),
    (lambda: modes.participation_fractions(np.where(np.eye(6)[:, :2] > 0, np.inf, 1.0)),
     r"R\[0, 0\] is inf"),
])
def test_spectral_helpers(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_dos_excludes_nan_frequencies():
    """Correct result: NaN frequencies (modes with Re lambda < 0) are left out of the counts,
    the normalisation stays the total number of modes (Eq. 3.25)."""
    edges = np.array([0.5, 1.5, 2.5])
    D = modes.density_of_states(np.array([1.0, np.nan, 2.0, 2.0]), 4, edges)
    assert np.allclose(D, [1 / 4, 2 / 4])


# --------------------------------------------------------------------------------------------
# rigidity
# --------------------------------------------------------------------------------------------
def test_linear_response_nan_state(fb):
    """The example of a NaN in q after construction: it returned a wrong G silently."""
    with pytest.raises(ValueError, match=r"packing\.q\[3, 0\] is nan"):
        rigidity.linear_response(spoil(fb, "q", (3, 0), np.nan), MODEL)


@pytest.mark.parametrize("which, match", [
    ("J", r"J\[\d+, \d+\] is nan"), ("b", r"b\[7\] is nan"), ("s", r"s\[2\] is inf"),
])
def test_nonaffine_direct_non_finite(fb, which, match):
    d = rigidity.derivatives(fb.copy(), MODEL)
    J, b, s = d["J"].tocsr(copy=True), d["b"].copy(), d["s"].copy()
    if which == "J":
        J.data[3] = np.nan
    elif which == "b":
        b[7] = np.nan
    else:
        s[2] = np.inf
    with pytest.raises(ValueError, match=match):
        rigidity.nonaffine_direct(J, b, s)


def test_nonaffine_direct_shapes(fb):
    d = rigidity.derivatives(fb.copy(), MODEL)
    with pytest.raises(ValueError, match=r"J must be square and b, s of length 48"):
        rigidity.nonaffine_direct(d["J"], d["b"][:-1], d["s"])


def test_jamming_check_nan(fb):
    with pytest.raises(ValueError, match=r"packing\.q\[0, 0\] is nan"):
        rigidity.jamming_check(spoil(fb, "q", (0, 0), np.nan), MODEL)


def test_linear_response_unjammed():
    """An unjammed packing (phi = 0.3, no contacts): a ValueError that says so, not a G."""
    p = new_packing(16, 0.3, seed=2)
    fire(p, MODEL.frictionless(), 1e-12)
    with pytest.raises(ValueError, match=r"jam|rattler|backbone|contact"):
        rigidity.linear_response(p, MODEL)


def test_linear_response_correct_sign(fb):
    """Correct result: a jammed FB packing has G = G_A + G_NA > 0, G_NA <= 0 (relaxation lowers
    the energy), and the direct solve and the eigen-expansion agree (to 1e-8 relative, the
    conditioning of a 48-dof solve)."""
    out = rigidity.linear_response(fb.copy(), MODEL, thesis=False)
    assert out["G_direct"] > 0 and out["GNA_direct"] <= 0
    assert abs(out["GNA_direct"] - out["GNA_eigen"]) <= 1e-8 * abs(out["GNA_direct"])


@pytest.mark.parametrize("call, match", [
    (lambda p: rigidity.rigidity(p, MODEL, matrix="inverse"), r"matrix"),
    (lambda p: rigidity.rigidity(p, MODEL, method="guess"), r"method"),
    (lambda p: rigidity.rigidity(p, MODEL, stress="xx"), r"stress"),
    (lambda p: rigidity.lambda_min(p, MODEL, method="power"), r"method must be 'auto'"),
    (lambda p: rigidity.lambda_min(p, MODEL, H=sp.eye(3)), r"H must have shape \(48, 48\)"),
    (lambda p: rigidity.lambda_min(spoil(p, "q", (2, 1), np.nan), MODEL), r"packing\.q\[2, 1\]"),
    (lambda p: rigidity.rigidity(spoil(p, "gamma", None, np.nan), MODEL), r"packing\.gamma "
                                                                           r"must be finite"),
    (lambda p: rigidity.linear_response(p, "hooke"), r"model must be a ContactModel"),
    (lambda p: shear.simulated_rigidity(p, MODEL, dgamma=0.0), r"dgamma"),
    (lambda p: shear.simulated_rigidity(p, MODEL, dgamma=math.nan), r"dgamma"),
])
def test_rigidity_arguments(fb, call, match):
    with pytest.raises(ValueError, match=match):
        call(fb.copy())


# --------------------------------------------------------------------------------------------
# store
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("call, match", [
    (lambda st: st.save("", {"seed": 1}), r"unit name must be"),
    (lambda st: st.save("_validation", {"seed": 1}), r"unit name must be"),
    (lambda st: st.save("a/b", {"seed": 1}), r"unit name must be"),
    (lambda st: st.save("u", [1, 2]), r"params must be a dict"),
    (lambda st: st.save("u", {"x": np.zeros(3)}), r"has no canonical JSON form"),
    (lambda st: st.save("u", {1: 2}), r"parameter keys must be str"),
    (lambda st: st.save("u", {"s": {1, 2}}), r"has no canonical JSON form"),
    (lambda st: st.save("u", {"seed": 1}, {"a b": np.zeros(2)}), r"array names must be "
                                                                  r"identifiers"),
    (lambda st: st.save("u", {"seed": 1}, {"a": np.array([object()])}), r"object dtype"),
    (lambda st: st.save("u", {"seed": 1}, scalars={"f": object()}), r"no canonical JSON form"),
])
def test_store_save_bad(tmp_path, call, match):
    with pytest.raises(ValueError, match=match):
        call(Store(tmp_path))


def test_canonical_non_finite_floats():
    """Correct result: non-finite parameters have a canonical, stable key."""
    assert canonical({"a": math.inf, "b": math.nan, "c": (1, 2)}) == {
        "a": "inf", "b": "nan", "c": [1, 2]}
    assert unit_key("u", {"mu": math.inf}) == unit_key("u", {"mu": float("inf")})


def _edit_sidecar(st, name, params, fn):
    js = st.paths(name, unit_key(name, params))[1]
    meta = json.loads(js.read_text())
    fn(meta)
    js.write_text(json.dumps(meta, indent=1, sort_keys=True))
    return js


@pytest.mark.parametrize("edit, reason", [
    (lambda m: m["scalars"].__setitem__("G", 0.123), "sidecar values checksum mismatch"),
    (lambda m: m["status"].__setitem__("converged", True), "sidecar values checksum mismatch"),
    (lambda m: m.__setitem__("wall_time_s", 0.0), "sidecar values checksum mismatch"),
    (lambda m: m.pop("meta_sha256"), "sidecar lacks 'meta_sha256'"),
    (lambda m: m.__setitem__("schema", "other/9"), "schema is not"),
    (lambda m: m["arrays"]["w"].__setitem__("shape", [4]), "sidecar values checksum mismatch"),
])
def test_store_edited_sidecar_never_used(tmp_path, edit, reason):
    st = Store(tmp_path)
    params = {"seed": 1}
    st.save("u", params, {"w": np.arange(3.0)}, scalars={"G": 0.5}, status={"converged": False})
    _edit_sidecar(st, "u", params, edit)
    ok, why = st.verify("u", unit_key("u", params))
    assert not ok and why.startswith(reason), why
    with pytest.warns(CorruptRecordWarning, match=r"u/[0-9a-f]{24}"):
        assert st.load("u", params) is None


def test_store_edited_sidecar_recomputed(tmp_path):
    st = Store(tmp_path)
    params = {"seed": 1}
    st.save("u", params, scalars={"G": 0.5})
    _edit_sidecar(st, "u", params, lambda m: m["scalars"].__setitem__("G", 9.0))
    with pytest.warns(CorruptRecordWarning, match=r"is corrupt .* recomputed"):
        rec = st.get_or_compute("u", params, lambda p: ({}, {"G": 0.5}))
    assert rec.scalars["G"] == 0.5 and st.computed == 1
    assert st.verify("u", unit_key("u", params)) == (True, "ok")


def test_store_edited_sidecar_refused_without_compute(tmp_path, monkeypatch):
    st = Store(tmp_path)
    params = {"seed": 1}
    st.save("u", params, scalars={"G": 0.5})
    _edit_sidecar(st, "u", params, lambda m: m["scalars"].__setitem__("G", 9.0))
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    with pytest.raises(NotComputedError, match=r"record u/[0-9a-f]{24} .* is corrupt \(sidecar "
                                               r"values checksum mismatch"):
        st.get_or_compute("u", params, lambda p: ({}, {"G": 0.5}))


def test_store_whitespace_is_not_corruption(tmp_path):
    """Correct result: re-indenting the sidecar changes no value, so the record stays valid."""
    st = Store(tmp_path)
    st.save("u", {"seed": 1}, scalars={"G": 0.1 + 0.2})
    js = _edit_sidecar(st, "u", {"seed": 1}, lambda m: None)
    js.write_text(json.dumps(json.loads(js.read_text()), indent=4))
    assert st.load("u", {"seed": 1}).scalars["G"] == 0.1 + 0.2


def test_store_truncated_arrays(tmp_path):
    st = Store(tmp_path)
    st.save("u", {"seed": 1}, {"w": np.arange(100.0)})
    npz = st.paths("u", unit_key("u", {"seed": 1}))[0]
    npz.write_bytes(npz.read_bytes()[:50])
    assert st.verify("u", unit_key("u", {"seed": 1})) == (False, "arrays checksum mismatch")


# --------------------------------------------------------------------------------------------
# sweep
# --------------------------------------------------------------------------------------------
def _unit(params):
    if params.get("fail"):
        raise ValueError(f"unit refused seed {params['seed']}")
    return {"x": np.array([float(params["seed"])])}


@pytest.mark.parametrize("call, match", [
    (lambda st: grid(seed=[]), r"grid axis 'seed' is empty"),
    (lambda st: make_executor(0), r"workers must be an integer >= 1"),
    (lambda st: make_executor(-2), r"workers must be an integer >= 1"),
    (lambda st: run_sweep(_unit, [{"x": np.ones(2)}], name="s", store=st, workers=1),
     r"no canonical JSON form"),
    (lambda st: run_sweep(_unit, grid(seed=[1]), name="_bad", store=st, workers=1),
     r"unit name must be"),
])
def test_sweep_bad(tmp_path, call, match):
    with pytest.raises(ValueError, match=match):
        call(Store(tmp_path))


def test_sweep_failing_unit_reported(tmp_path):
    """Status outcome: a unit that raises is listed with its error; the others are stored."""
    res = run_sweep(_unit, grid(seed=[1, 2], fail=[False]) + [{"seed": 3, "fail": True}],
                    name="s", store=Store(tmp_path), workers=1, progress=False)
    assert not res.ok and len(res.failures) == 1 and res.computed == 2
    assert "unit refused seed 3" in str(res.failures[0]) and res.records[2] is None
    with pytest.raises(RuntimeError, match=r"1 of 3 units failed"):
        res.raise_on_failure()


def test_sweep_corrupt_record_recomputed(tmp_path):
    st = Store(tmp_path)
    pts = grid(seed=[1, 2])
    run_sweep(_unit, pts, name="s", store=st, workers=1, progress=False)
    _edit_sidecar(st, "s", pts[0], lambda m: m.__setitem__("wall_time_s", -1.0))
    with pytest.warns(CorruptRecordWarning, match=r"s/[0-9a-f]{24}: sidecar values checksum"):
        res = run_sweep(_unit, pts, name="s", store=st, workers=1, progress=False)
    assert res.computed == 1 and res.cached == 1 and res.records[0]["x"][0] == 1.0


def test_sweep_corrupt_record_refused_without_compute(tmp_path, monkeypatch):
    st = Store(tmp_path)
    pts = grid(seed=[1])
    run_sweep(_unit, pts, name="s", store=st, workers=1, progress=False)
    _edit_sidecar(st, "s", pts[0], lambda m: m["params"].__setitem__("seed", 1))  # no change
    _edit_sidecar(st, "s", pts[0], lambda m: m.__setitem__("host", "elsewhere"))
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    with pytest.raises(NotComputedError, match=r"corrupt, not used: s/[0-9a-f]{24}"):
        run_sweep(_unit, pts, name="s", store=st, workers=1, progress=False)


def test_sweep_empty_points(tmp_path):
    """Correct result: no points, nothing computed, no records."""
    res = run_sweep(_unit, [], name="s", store=Store(tmp_path), workers=1, progress=False)
    assert res.ok and res.records == [] and res.computed == 0


# --------------------------------------------------------------------------------------------
# CLI (in-process through cli.main; nothing long may start before the error)
# --------------------------------------------------------------------------------------------
from thesis_repro.app import cli  # noqa: E402

CHAPTER = '''
# %%
open({marker!r}, "w").write("ran")
'''


@pytest.fixture
def proj(tmp_path):
    """A chapters folder whose only chapter leaves a marker file if it is ever executed, a
    validation folder with one trivial test, a regular file (a path that cannot be a folder) and
    a folder nothing can be created in (/proc, also for root)."""
    (tmp_path / "chapters").mkdir()
    marker = tmp_path / "ran.txt"
    (tmp_path / "chapters" / "ch2_probe.py").write_text(CHAPTER.format(marker=str(marker)))
    (tmp_path / "validation").mkdir()
    (tmp_path / "validation" / "test_v.py").write_text("def test_C21_ok():\n    assert True\n")
    (tmp_path / "afile").write_text("x")
    return tmp_path


def _run(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _one_line_exit_2(rc, err, *needles):
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("thesis-repro: error:"), err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


UNWRITABLE = "/proc/thesis-repro-cannot-exist"


@pytest.mark.parametrize("argv, needles", [
    (["reproduce", "--results", "{f}/sub"], ["results folder", "is not a folder"]),
    (["reproduce", "--figures", "{f}/sub"], ["figures folder", "is not a folder"]),
    (["reproduce", "--figures", UNWRITABLE], ["figures folder", "not writable"]),
    (["reproduce", "--results", UNWRITABLE + "/r"], ["results folder", "not writable"]),
    (["reproduce", "--report", "{f}/rep"], ["report folder", "is not a folder"]),
    (["reproduce", "--results", "{f}"], ["results", "is not a folder"]),
    (["figures", "--figures", "{f}/x"], ["figures folder"]),
    (["figures", "--figures", UNWRITABLE], ["not writable"]),
    (["validate", "--results", "{f}/v"], ["results folder"]),
    (["validate", "--report", UNWRITABLE], ["report folder", "not writable"]),
    (["notebook", "ch2", "--out", "{f}/nb.ipynb"], ["--out folder", "is not a folder"]),
    (["notebook", "ch2", "--out", UNWRITABLE + "/nb.ipynb"], ["--out folder", "not writable"]),
    (["notebook", "ch2", "--out", "{d}"], ["is a folder"]),
    (["notebook", "ch2", "--figures", UNWRITABLE], ["figures folder"]),
    (["bench", "--results", "{f}/b", "--json", "{f}"], ["results folder"]),
    (["bench", "--json", "{d}/none.json"], ["does not exist"]),
    (["bench", "--json", "{f}"], ["not a pytest-benchmark JSON"]),
    (["bench", "--json", "{f}", "--markdown", UNWRITABLE + "/b.md"], ["--markdown folder"]),
    (["report", "--report", "{f}/r"], ["report folder"]),
    (["figures", "--timeout", "inf"], ["--timeout"]),
    (["figures", "--timeout", "nan"], ["--timeout"]),
    (["notebook", "ch2", "--timeout", "0"], ["--timeout"]),
    (["reproduce", "--only", ","], ["--only"]),
    (["validate", "--only", "C0"], ["unknown claim id"]),
])
def test_cli_bad_paths_one_line_before_work(proj, argv, needles, capsys):
    full = [a.format(f=proj / "afile", d=proj) for a in argv]
    if full[0] in ("reproduce", "figures", "notebook"):
        full += ["--chapters", proj / "chapters"]
    if full[0] in ("reproduce", "validate"):
        full += ["--validation", proj / "validation"]
    if "--results" not in full:
        full += ["--results", proj / "res"]
    if "--figures" not in full and full[0] != "bench":
        full += ["--figures", proj / "fig"]
    rc, _, err = _run(full, capsys)
    _one_line_exit_2(rc, err, *needles)
    assert not (proj / "ran.txt").exists()          # the chapter never started


@pytest.mark.parametrize("verb", ["reproduce", "figures", "validate", "notebook"])
def test_cli_scale_from_environment(proj, verb, monkeypatch, capsys):
    monkeypatch.setenv("THESIS_REPRO_SCALE", "huge")
    argv = [verb] + (["ch2"] if verb == "notebook" else []) + [
        "--results", proj / "res", "--figures", proj / "fig"]
    argv += (["--chapters", proj / "chapters"] if verb != "validate" else
             ["--validation", proj / "validation"])
    rc, _, err = _run(argv, capsys)
    _one_line_exit_2(rc, err, "unknown scale 'huge'", "THESIS_REPRO_SCALE", "quick, paper")
    assert not (proj / "ran.txt").exists()


@pytest.mark.parametrize("workers", ["many", "0"])
def test_cli_workers_from_environment(proj, workers, monkeypatch, capsys):
    monkeypatch.setenv("THESIS_REPRO_WORKERS", workers)
    rc, _, err = _run(["reproduce", "--chapters", proj / "chapters", "--no-validate",
                       "--results", proj / "res", "--figures", proj / "fig"], capsys)
    _one_line_exit_2(rc, err, "THESIS_REPRO_WORKERS must be an integer >= 1")
    assert not (proj / "ran.txt").exists()


def test_cli_results_env_is_a_file(proj, monkeypatch, capsys):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(proj / "afile"))
    rc, _, err = _run(["results"], capsys)
    _one_line_exit_2(rc, err, "is not a folder")


def test_cli_results_verify_names_corrupt_records(proj, capsys):
    st = Store(proj / "res")
    for seed in (1, 2, 3):
        st.save("units", {"seed": seed}, {"w": np.arange(3.0)}, scalars={"G": 0.5})
    _edit_sidecar(st, "units", {"seed": 2}, lambda m: m["scalars"].__setitem__("G", 0.7))
    npz = st.paths("units", unit_key("units", {"seed": 3}))[0]
    npz.write_bytes(npz.read_bytes()[:-3] + b"xyz")
    rc, out, _ = _run(["results", "--verify", "--results", proj / "res"], capsys)
    k2, k3 = unit_key("units", {"seed": 2}), unit_key("units", {"seed": 3})
    assert rc == 1
    assert f"units/{k2}: sidecar values checksum mismatch" in out
    assert f"units/{k3}: arrays checksum mismatch" in out
    assert unit_key("units", {"seed": 1}) not in out


def test_cli_results_clean_store_exit_0(proj, capsys):
    Store(proj / "res").save("units", {"seed": 1}, {"w": np.zeros(2)})
    rc, out, _ = _run(["results", "--verify", "--results", proj / "res"], capsys)
    assert rc == 0 and "corrupt (never used" not in out


def test_cli_validate_keyword_selecting_nothing(proj, capsys):
    """``validate -k zzz``: exit 2 in one line, and the full verdicts are not replaced."""
    vdir = proj / "res" / "_validation"
    vdir.mkdir(parents=True)
    full = {"claims": {}, "partial": False, "digest": "d", "marker": "full run"}
    (vdir / "summary.json").write_text(json.dumps(full))
    rc, _, err = _run(["validate", "-k", "zzz", "--validation", proj / "validation",
                       "--results", proj / "res", "--figures", proj / "fig"], capsys)
    _one_line_exit_2(rc, err, "-k 'zzz' selects no test")
    assert json.loads((vdir / "summary.json").read_text())["marker"] == "full run"


def test_cached_edited_value_recomputed(tmp_path):
    """The example of a number edited in a cached chapter result (it reached a figure title):
    the sidecar checksum catches it and the value is recomputed, not used."""
    from thesis_repro.store.cached import cached
    st = Store(tmp_path)
    calls = []

    def compute():
        calls.append(1)
        return {"G": 0.0019, "title": "G = 0.0019"}
    assert cached("ch3_probe", {"n": 16}, compute, store=st)["G"] == 0.0019
    name, key = "ch3_probe", st.keys("ch3_probe")[0]
    js = st.paths(name, key)[1]
    js.write_text(js.read_text().replace("0.0019", "-0.0086"))
    with pytest.warns(CorruptRecordWarning, match=r"ch3_probe/[0-9a-f]{24} is corrupt"):
        value = cached("ch3_probe", {"n": 16}, compute, store=st)
    assert value == {"G": 0.0019, "title": "G = 0.0019"} and len(calls) == 2
