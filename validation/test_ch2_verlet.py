"""C1 (Sec. 2.4.1): accuracy of the velocity-Verlet scheme, Eqs. (2.42)-(2.44).

Thesis: "second-order for q, first-order for q-dot" with velocity-dependent forces, second order
for both with conservative forces.  Read against its derivation (Eqs. 2.28-2.41) this is the
one-step (local) error: O(dt^3) for q, O(dt^2) for q-dot with velocity-dependent forces, O(dt^3)
for both without.  The global error at fixed final time is derived in chapters/ch2_verlet_accuracy.py:
O(dt^2) for conservative forces, O(dt) for BOTH q and q-dot with velocity-dependent forces (and
for frictional contacts whose normal rotates, through the tangential history).  The global
orders asserted here are the derived ones; the thesis's "second order for q" does not hold for
the global error of q.

Tolerance of every order (``verlet_accuracy.order_tolerance``): 3 standard errors of the
least-squares slope + the measured curvature of the log-log curve inside the fit window (slope of
the large-dt half minus slope of the small-dt half) + 0.05 for the unresolved next term of the
error expansion.  Fits use dt <= 0.1 / (fastest rate of the system) and errors above 1e-13
(local) / 1e-11 (global), the round-off / reference-accuracy floors.
"""
import math

import pytest

from thesis_repro.studies import verlet_accuracy as va
from thesis_repro.app.report import record_claim

VELOCITY_DEPENDENT = ("damped", "hertz_dashpot", "hooke_drag")
CONSERVATIVE = ("harmonic", "hertz_normal")
ELASTIC_HISTORY = ("hertz_tangential",)


@pytest.fixture(scope="module")
def results(scale):
    return va.run_chapter2(scale)


def _check(results, names, kind, var, derived, conventions=("fresh", "scheme")):
    """(ok, measured dict, tolerance dict, failure lines) for the fits of ``names``."""
    measured, tols, bad = {}, {}, []
    for name in names:
        if name not in results:
            continue
        m = results[name]
        for conv in conventions:
            key = (kind, var, conv)
            if key not in m.fits:
                continue
            f = m.fits[key]
            tol = va.order_tolerance(f)
            label = f"{name}/{conv}" if kind == "local" else name
            measured[label] = [round(f.slope, 4), round(f.stderr, 4)]
            tols[label] = round(tol, 4)
            if not abs(f.slope - derived) <= tol:
                bad.append(f"{label}: order {f.slope:.4f} ± {f.stderr:.4f} (n={f.n}, "
                           f"curvature {f.curvature:.3f}), derived {derived:g}, tol {tol:.3f}")
    return not bad, measured, tols, bad


def _assert(claim_text, results, names, kind, var, derived, note="", **kw):
    ok, measured, tols, bad = _check(results, names, kind, var, derived, **kw)
    slopes = [v[0] for v in measured.values()]
    record_claim("C1", measured={f"{kind} order of {var} [slope, stderr]": measured},
                 tolerance={"rule": "3 stderr + curvature + 0.05", "per fit": tols},
                 verdict="reproduced" if ok else "not reproduced", figures=["fig_2_1"],
                 note=note or claim_text,
                 headline=(f"{kind} order of {var}: {min(slopes):.3f} .. {max(slopes):.3f} over "
                           f"{len(slopes)} fits (derived {derived:g})") if slopes else None,
                 thesis=(f"local order {derived:g} (Eqs. 2.42-2.44)" if kind == "local" else
                         "not stated (global orders measured here)"),
                 scale="quick", N="1-2 grains")
    assert measured, f"C1: no fits for {names}"
    assert ok, f"C1: {claim_text}: " + "; ".join(bad)


def test_C1_local_order_q(results):
    """C1: one-step error of q is O(dt^3) with and without velocity-dependent forces (Eq. 2.41)."""
    _assert("local error of q is O(dt^3)", results, list(results), "local", "q", 3.0)


def test_C1_local_order_velocity_dependent(results):
    """C1: one-step error of q-dot is O(dt^2) with velocity-dependent forces (Eq. 2.38), in both
    first-step conventions (fresh f(q, qdot) and the scheme's f(q, Q(t - dt)))."""
    _assert("local error of q-dot is O(dt^2) with dashpots/drag", results, VELOCITY_DEPENDENT,
            "local", "qdot", 2.0)


def test_C1_local_order_conservative(results):
    """C1: one-step error of q-dot is O(dt^3) for conservative forces (and for the elastic
    tangential spring: its history error enters q-dot only at O(dt^3))."""
    _assert("local error of q-dot is O(dt^3) without velocity dependence", results,
            CONSERVATIVE + ELASTIC_HISTORY, "local", "qdot", 3.0)


def test_C1_local_qdot_leading_coefficient(results):
    """C1 (derivation check): the O(dt^2) q-dot error is -(c dt^2) (df/dqdot) f with c = 1/4
    for the integrator's fresh first step and c = 1/2 for the scheme's own force (the Eq. 2.38
    term), so the two conventions differ by exactly a factor 2.

    Tolerance 1e-2 relative: the measured coefficient err/dt^2 is taken at the smallest dt
    (1e-5 t0) where the next term is O(dt * rate) <~ 1e-4 relative; the central-difference
    derivative (h = 1e-6) is accurate to ~1e-10.
    """
    systems = va.standard_systems(include_variants=False)
    measured, bad = {}, []
    for name in VELOCITY_DEPENDENT:
        m = results[name]
        for conv in ("fresh", "scheme"):
            pred = va.predicted_qdot_coefficient(systems[name], conv)
            meas = va.measured_qdot_coefficient(m.local[conv])
            rel = abs(meas / pred - 1.0)
            measured[f"{name}/{conv}"] = {"measured": meas, "derived": pred, "rel": rel}
            if not rel < 1e-2:
                bad.append(f"{name}/{conv}: {meas:.6g} vs derived {pred:.6g}")
        measured[f"{name}/ratio scheme:fresh"] = m.qdot_ratio
        if not abs(m.qdot_ratio - 2.0) < 2e-2:
            bad.append(f"{name}: ratio {m.qdot_ratio:.5f}, derived 2")
    record_claim("C1", measured=measured, tolerance="relative 1e-2 (next term O(dt rate) ~ 1e-4)",
                 verdict="reproduced" if not bad else "not reproduced", figures=["fig_2_1"],
                 note="leading local q-dot error coefficient equals the derived (dt^2/4) f df/dqdot",
                 headline=f"leading local q-dot error coefficient: max relative deviation from "
                          f"the derived (dt^2/4) f df/dqdot "
                          f"{max((v['rel'] for v in measured.values() if isinstance(v, dict)), default=float('nan')):.1e}",
                 thesis="O(dt^2) local q-dot error with velocity-dependent forces (Eq. 2.44)",
                 scale="quick", N="1-2 grains")
    assert not bad, "C1: " + "; ".join(bad)


def test_C1_global_order_conservative(results):
    """C1 (global, derived): conservative forces give the symplectic velocity Verlet, global
    error O(dt^2) for q and q-dot at fixed final time."""
    _assert("global error of q is O(dt^2) (conservative)", results, CONSERVATIVE, "global",
            "q", 2.0)
    _assert("global error of q-dot is O(dt^2) (conservative)", results, CONSERVATIVE, "global",
            "qdot", 2.0)


def test_C1_global_order_velocity_dependent_first_order(results):
    """C1 (global, derived): with velocity-dependent forces the O(dt^2) one-step error of q-dot
    is systematic, so the global error of q-dot AND of q is O(dt).  The thesis's "second order
    for q" is a one-step statement; globally q is first order (measured, asserted here)."""
    note = ("thesis: 'second-order for q' — true for the one-step error only; measured global "
            "order of q with dashpots/drag is 1")
    _assert("global error of q is O(dt) with velocity-dependent forces", results,
            VELOCITY_DEPENDENT, "global", "q", 1.0, note=note)
    _assert("global error of q-dot is O(dt) with velocity-dependent forces", results,
            VELOCITY_DEPENDENT, "global", "qdot", 1.0, note=note)


def test_C1_tangential_history_orders(results):
    """C1 (history, derived): the history increment dt Q projected with the new-position normal
    errs by O(dt^2) per step when the normal rotates, so xi_T is first order globally, and with
    it q and q-dot even for the elastic (non-dissipative) frictional contact."""
    frictional = ELASTIC_HISTORY + ("hertz_dashpot", "hooke_drag", "hertz_dashpot_noproj")
    _assert("local error of xi_T is O(dt^2) (rotating normal)", results, frictional, "local",
            "xi", 2.0)
    _assert("global error of xi_T is O(dt)", results, frictional, "global", "xi", 1.0)
    _assert("global error of q is O(dt) for the elastic tangential spring", results,
            ELASTIC_HISTORY, "global", "q", 1.0)
    _assert("global error of q-dot is O(dt) for the elastic tangential spring", results,
            ELASTIC_HISTORY, "global", "qdot", 1.0)


def test_C1_orders_are_distinguished(results):
    """C1: the fits separate the competing orders (each tolerance is below half the distance
    to the next integer order), so passing the tests above is not vacuous."""
    wide = [f"{m.name} {k}: tol {va.order_tolerance(f):.3f}"
            for m in results.values() for k, f in m.fits.items()
            if k[1] in ("q", "qdot") and not va.order_tolerance(f) < 0.5]
    assert not wide, "C1: tolerances too wide to tell orders apart: " + "; ".join(wide)


def test_C1_history_error_comes_from_rotating_normal():
    """C1 (history, control): with dn/dt = 0 at the start (central approach, spins only) the
    O(dt^2) term of the local xi_T error vanishes and the local error is O(dt^3), as derived —
    the O(dt^2) of the oblique impact is due to the new-position normal used in the increment."""
    from thesis_repro import ContactModel
    s = va.central_impact_system(ContactModel(normal="hertz", kt=1.0))
    curve = va.local_errors(s, va.scale_grids("quick")["local_dts"])
    f = curve.fit("xi", floor=va.LOCAL_FLOOR, dt_max=va.ASYMPTOTIC / s.fastest_rate())
    tol = va.order_tolerance(f)
    record_claim("C1", measured={"local order of xi_T, central impact": [f.slope, f.stderr]},
                 tolerance=f"3 stderr + curvature + 0.05 = {tol:.3f}",
                 verdict="reproduced" if abs(f.slope - 3.0) <= tol else "not reproduced",
                 figures=["fig_2_1"], note="control: non-rotating normal gives O(dt^3) history error",
                 headline=f"local order of xi_T with dn/dt(0) = 0: {f.slope:.3f} +- {f.stderr:.3f} "
                          "(derived 3)", scale="quick", N="2 grains", samples=1)
    assert abs(f.slope - 3.0) <= tol, (
        f"C1: local xi_T order with dn/dt(0) = 0 is {f.slope:.4f} ± {f.stderr:.4f}, derived 3 "
        f"(tol {tol:.3f})")
