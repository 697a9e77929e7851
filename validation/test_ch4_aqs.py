"""Chapter 4 / Appendices F, G, I, J claims at quick scale (SPEC §5: C14–C20, C22).

Shared AQS runs come from thesis_repro.studies.ch4_aqs (cached under $THESIS_REPRO_RESULTS/ch4).
Quick scale: one N = 128 harmonic sample (seed 1, phi = 0.90, k_T/k_N = 1) sheared to
gamma = 0.046 with Delta gamma_in = 1e-4 (two plastic events), refined branches down to
Delta gamma_Th = 1e-8, the no-projection model to gamma = 0.01 (App. F) and a frictionless
Hertz control (N = 64).
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from thesis_repro.app.report import record_claim
import pytest

import thesis_repro as tr
from thesis_repro.studies import ch4_aqs as runs
from thesis_repro.analysis import rigidity as rg
from thesis_repro.protocols.aqs import Event

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


@pytest.fixture(scope="session")
def spec(scale):
    return runs.quick_spec(scale)


@pytest.fixture(scope="session")
def coarse(spec):
    return runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)


@pytest.fixture(scope="session")
def fine(spec, coarse):
    """Delta gamma_Th = 1e-8 to gamma_max, branched at the first coarse event (at the paper
    scale with the stall cap of the spec: the thesis's criterion stalls at gamma ~ 0.313)."""
    return runs.branch_run("harmonic", spec.n, spec.seed, spec.gamma_max, 1e-8, coarse,
                           stall_trials=spec.fine_stall_trials)


def _clean(R):
    """Steps without a plastic event, contact change, contact opened by the affine step or
    history reset (the Taylor expansion of Eq. 4.51 holds only on a smooth branch)."""
    ok = ((R["event"] == 0) & (R["created"] == 0) & (R["broken"] == 0)
          & (R["affine_broken"] == 0) & (R["reset"] == 0))
    ok[0] = False
    ok[1:] &= ok[:-1] | True
    return ok


def test_C14_sigma_th_matches_sigma_away_from_events(coarse, spec):
    """C14 (Fig. 4.1): sigma_th of Eq. (4.51) equals the simulated stress on smooth steps to the
    Taylor remainder (plus, for the Hessian theory, its model error |g_H - g_J| Delta gamma),
    and fails at the events."""
    R = coarse.records
    assert np.all(R["residual"] < tr.F_TH)
    ok = _clean(R)
    dg = R["dgamma"]
    # Taylor remainder of Eq. (4.51): |sigma(g+dg) - sigma(g) - g(g) dg| <= max|g'| dg^2 / 2,
    # g' estimated from consecutive theory rigidities on the same smooth stretch; factor 2 margin
    gp = np.abs(np.diff(R["g_th_jac"])) / dg[1:]
    gp_max = np.nanmax(gp[ok[1:] & ok[:-1]])
    taylor = gp_max * dg ** 2 / 2
    # exact linear response (kernel Jacobian): only the Taylor remainder
    sig_th_jac = np.r_[np.nan, R["sigma"][:-1] + R["g_th_jac"][:-1] * dg[1:]]
    e_jac = np.abs(sig_th_jac - R["sigma"])[ok]
    in_jac = e_jac <= 2 * taylor[ok] + 1e-12
    # thesis's Hessian theory: Taylor remainder plus its model error |g_H - g_J| dg (the
    # projection's history term, App. I), measured per step
    e_h = np.abs(R["sigma_th"] - R["sigma"])[ok]
    model_err = np.abs(np.r_[np.nan, R["g_th"][:-1] - R["g_th_jac"][:-1]]) * dg
    in_h = e_h <= 2 * taylor[ok] + model_err[ok] + 1e-12
    rel = e_h.max() / np.abs(R["sigma"][ok]).max()
    frac = ok[1:].mean()
    print(f"C14: {ok.sum()} clean steps ({frac:.1%}); max|sigma_th - sigma| = {e_h.max():.2e} "
          f"(Hessian), {e_jac.max():.2e} (Jacobian); relative {rel:.1e}")
    # and it does fail at the events (the thesis's inset of Fig. 4.1)
    ev = R["event"] > 0
    e_ev = np.abs(R["sigma_th"] - R["sigma"])[ev]
    fails = bool(np.all(e_ev > 10 * taylor[ev]))
    within = bool(in_jac.all() and in_h.all())
    record_claim("C14", measured={"max|sigma_th - sigma| smooth (Hessian)": float(e_h.max()),
                                  "max|sigma_th - sigma| smooth (Jacobian)": float(e_jac.max()),
                                  "smooth steps outside the bound (Hessian, Jacobian)":
                                      [int((~in_h).sum()), int((~in_jac).sum())],
                                  "min|sigma_th - sigma| at events": float(e_ev.min()),
                                  "smooth steps": int(ok.sum())},
                 tolerance="2 x Taylor remainder (+ |g_H - g_J| dgamma for the Hessian)",
                 verdict="reproduced" if within and fails else "not reproduced",
                 figures=["fig_4_1"],
                 headline=f"smooth steps: |sigma_th - sigma| <= {e_h.max():.1e} k_N "
                          f"({rel:.0e} of sigma; {e_jac.max():.0e} with the exact Jacobian), "
                          f"{int((~in_h).sum())} of {int(ok.sum())} outside the Taylor bound; at "
                          f"{int(ev.sum())} events >= {e_ev.min():.1e} k_N",
                 thesis="difference 'almost invisible' except near gamma_c (Fig. 4.1)",
                 scale=spec.scale, N=spec.n, samples=1)
    assert in_jac.all(), (f"exact-Jacobian sigma_th error max {e_jac.max():.3e} vs Taylor "
                          f"{np.nanmax(taylor):.3e} ({int((~in_jac).sum())} steps outside)")
    assert in_h.all(), f"Hessian sigma_th error max {e_h.max():.3e}"
    assert fails


#: Strain range of the thesis's C15 comparison (Fig. 4.2: "below gamma = 0.08").
C15_GAMMA = 0.08


@pytest.fixture(scope="session")
def c15_runs(spec):
    """Delta gamma_Th = 1e-4 and 1e-8 runs to gamma = 0.08 for C15 (store records; at paper
    scale the spec's runs themselves, which reach 0.5).  Cost at quick scale, measured: 40 + 41
    CPU-s once (N = 128, load ~10 on 2 cores), then loaded from the store."""
    gmax = max(spec.gamma_max, C15_GAMMA)
    c = runs.coarse_run("harmonic", spec.n, spec.seed, gmax)
    rf, fev, _ = runs.branch_run("harmonic", spec.n, spec.seed, gmax, 1e-8, c,
                                 stall_trials=spec.fine_stall_trials)
    return c, rf, fev


def test_C15_sigma_independent_of_dgamma_th(c15_runs, scale):
    """Fig. 4.2: sigma(gamma) for Delta gamma_Th = 1e-4 and 1e-8 coincide for gamma < 0.08.

    Up to the first coarse plastic step the two runs are the same computation (bit for bit).
    After it they resolve each event at different strains (the coarse run within 1e-4 of
    gamma_c, the fine one within 1e-8) and on different strain grids, so the fine stress is
    interpolated at the coarse strains.  Asserted: (1) at every coarse point the difference is
    bounded by events out of phase (derivation below); (2) on smooth points the typical (median)
    difference is below a typical (median) event stress drop, i.e. the curves coincide on the
    scale of the events that Fig. 4.2 shows.  MEASURED (quick scale, seed 1): identical up to
    gamma = 0.0375; smooth-point median |Delta sigma| 2e-8 k_N up to the large event at 0.0675
    (isolated points up to 4e-5 k_N where one run has resolved an event and the other not yet);
    after it (and the fine run's cascade of small history-reset events near 0.0689) the runs sit
    on branches offset by 5e-6 to 3e-5 k_N (median 6e-6, 0.04 % of sigma): the tangential
    history is path dependent (Eq. 4.10) and the two runs' relaxation paths through the event
    differ.  Hence "partly reproduced": the same curve on the scale of the events (median coarse
    drop 2e-5 k_N), not the same state after gamma = 0.0675.
    """
    c, Rf, fev = c15_runs
    c15_scale = scale
    Rc = c.records
    g_ev = Event.of(c.events[0]).gamma_minus
    k = int(np.flatnonzero(np.isclose(Rc["gamma"], g_ev, rtol=0, atol=1e-12))[0])
    assert np.array_equal(Rc["sigma"][:k + 1], Rf["sigma"][:k + 1])
    sel = np.arange(k + 1, len(Rc["gamma"]))
    sel = sel[Rc["gamma"][sel] <= C15_GAMMA + 1e-12]
    gc, sc = Rc["gamma"][sel], Rc["sigma"][sel]
    gf, sf, evf = Rf["gamma"], Rf["sigma"], Rf["event"] > 0
    # (1) every coarse point: the runs resolve each event at different strains (the coarse run
    # within Delta gamma_in = 1e-4 of gamma_c), so between the two resolutions one run has
    # dropped and the other not: |Delta sigma| <= drop + g Delta gamma_in per event out of phase;
    # bound for two events out of phase at once (coarse events 0.0690/0.0691 are 1e-4 apart)
    sf_at = np.interp(gc, gf, sf)
    d_all = np.abs(sc - sf_at)
    drops = np.array([abs(Event.of(e).drop) for e in c.events
                      if Event.of(e).gamma_minus <= C15_GAMMA])
    bound = 2 * (drops.max() + np.nanmax(Rc["g_th"]) * 1e-4)
    assert d_all.max() <= bound, (d_all.max(), bound)
    # (2) smooth points: coarse step (gamma_k - 1e-4, gamma_k] without a coarse event and the
    # bracketing fine records joined by steps without a fine event; the fine stress is
    # interpolated linearly (error <= |g'| h^2 / 8 <= 10 k_N * (1e-4)^2 / 8 ~ 1e-8 k_N)
    b = np.searchsorted(gf, gc - 1e-13)
    a = np.maximum(b - 1, 0)
    exact = np.abs(gf[np.minimum(b, len(gf) - 1)] - gc) < 1e-12
    smooth = (Rc["event"][sel] == 0) & (b < len(gf)) & (b > 0)
    smooth &= ~evf[np.minimum(b, len(gf) - 1)] | exact
    d = d_all[smooth]
    med_drop = np.median(drops)
    late = gc[smooth] > Event.of(c.events[min(3, len(c.events) - 1)]).gamma_plus
    print(f"C15: sigma identical (bit for bit) up to gamma = {g_ev:.4f}; to gamma = "
          f"{C15_GAMMA}: coarse {len(drops)} events, fine {int(evf[gf <= C15_GAMMA].sum())}; "
          f"all points max|Delta sigma| = {d_all.max():.2e} <= {bound:.2e}; "
          f"{smooth.sum()} smooth points: median {np.median(d):.2e}, max {d.max():.2e}; "
          f"median coarse drop {med_drop:.2e}; sigma ~ {np.abs(sc).max():.2e}; smooth points "
          f"before / after gamma = {c.events[min(3, len(c.events) - 1)]['scalars'][1]:.4f}: "
          f"median {np.median(d[~late]):.2e} / {np.median(d[late]) if late.any() else np.nan:.2e}")
    record_claim("C15", measured={
        "gamma range": C15_GAMMA, "identical up to gamma": float(g_ev),
        "max |Delta sigma| all points": float(d_all.max()),
        "median |Delta sigma| smooth points": float(np.median(d)),
        "max |Delta sigma| smooth points": float(d.max()),
        "median |Delta sigma| smooth points after 4th coarse event":
            float(np.median(d[late])) if late.any() else float("nan"),
        "median coarse stress drop": float(med_drop)},
        tolerance="all points <= 2 (max drop + g Delta gamma_in); smooth points: median < median "
                  "coarse stress drop", verdict="partly reproduced", figures=["fig_4_2"],
        note="bitwise equal before the first event; after the large event the runs sit on "
             "branches offset by a fraction of a small drop (history path dependence)",
        headline=f"Delta gamma_Th = 1e-4 vs 1e-8: identical to gamma = {g_ev:.4f}; to gamma = "
                 f"{C15_GAMMA}: median |Delta sigma| {np.median(d):.1e} k_N on smooth points "
                 f"(median drop {med_drop:.1e})",
        thesis="no Delta gamma_Th dependence for gamma < 0.08 (Fig. 4.2)",
        scale=c15_scale, N=int(c.packing.n), samples=1)
    assert smooth.sum() >= 0.5 * len(gc)
    # the curves coincide on the scale of the events: typical difference below a typical drop
    assert np.median(d) < med_drop


@pytest.fixture(scope="session")
def gamma_c_series(spec, coarse):
    out = {}
    for th in spec.th_list:
        if th == 1e-4:
            ev = coarse.events[0]
        else:
            g0 = Event.of(coarse.events[0]).gamma_minus
            _, evs, _ = runs.branch_run("harmonic", spec.n, spec.seed, g0 + 2e-4, th, coarse)
            ev = evs[0]
        out[th] = ev
    return out


def test_C17_gamma_c_converges(gamma_c_series, spec):
    """Fig. G.2: gamma_c (strain of the plastic step's end) converges as Delta gamma_Th -> 0;
    the thesis finds it unchanged below 1e-6.  Decimal refinement brackets gamma_c within
    Delta gamma_Th, so |gamma_c(th) - gamma_c(1e-8)| <= th + 1e-8 is the convergence bound."""
    gc = {th: Event.of(ev).gamma_plus for th, ev in gamma_c_series.items()}
    ref = gc[min(gc)]
    below = {th: abs(g - ref) for th, g in gc.items() if th <= 1e-6}
    ok = all(abs(g - ref) <= th + min(gc) + 1e-13 for th, g in gc.items())
    record_claim("C17", measured={f"gamma_c (Delta gamma_Th={th:g})": g for th, g in gc.items()},
                 tolerance="|gamma_c(th) - gamma_c(finest)| <= th + finest (decimal bracket)",
                 verdict="reproduced" if ok else "not reproduced", figures=["fig_G_2"],
                 headline=f"gamma_c = {ref:.8f} at Delta gamma_Th = {min(gc):g}; for "
                          f"Delta gamma_Th <= 1e-6 within {max(below.values()):.1e} of it; "
                          f"{gc[max(gc)]:.6f} at {max(gc):g}",
                 thesis="gamma_c = 0.013334 unchanged for Delta gamma_Th <= 1e-6 (its sample; "
                        "0.01330 at 1e-4; Fig. G.2)",
                 scale=spec.scale, N=spec.n, samples=1)
    for th, g in gc.items():
        assert abs(g - ref) <= th + min(gc) + 1e-13, (th, g, ref)
    print("C17: gamma_c(th) =", {f"{k:g}": f"{v:.10f}" for k, v in gc.items()})


@pytest.fixture(scope="session")
def event_rows(fine):
    """Per event of the Delta gamma_Th = 1e-8 branch: (gamma_c+, lambda(gamma_c-) /
    lambda(gamma_c - 1e-4), lambda(gamma_c-), lambda(gamma_c+), contacts created + broken,
    resolved jump or contact change)."""
    R, events, _ = fine
    rows = []
    for ev in events:
        g_plus = Event.of(ev).gamma_plus
        lam_m, lam_p = Event.of(ev).lambda_minus, Event.of(ev).lambda_plus
        far = np.flatnonzero(np.abs(R["gamma"] - (g_plus - 1e-4)) < 5e-9)
        if far.size == 0:
            far = np.flatnonzero(R["gamma"] <= g_plus - 1e-4)[-1:]
        lam_far = R["lambda_min"][far[-1]]
        ratio = lam_m / lam_far
        print(f"gamma_c = {g_plus:.10f}: lambda(gamma_c - 1e-4) = {lam_far:.6e}, "
              f"lambda(gamma_c-) = {lam_m:.6e}, ratio {ratio:.4f}; lambda(gamma_c+) = "
              f"{lam_p:.6e}; contacts created {len(ev['created'])}, broken {len(ev['broken'])}")
        # C22: the jump over 1e-8 exceeds the smooth change over 1e-4 before the event, or
        # contacts change
        nc = len(ev["created"]) + len(ev["broken"])
        jump = abs(lam_p - lam_m) > 0 and (abs(lam_p - lam_m) > abs(lam_m - lam_far) or nc > 0)
        rows.append((g_plus, ratio, lam_m, lam_p, nc, jump))
    return rows


def test_C16_no_precursor(event_rows, spec):
    """Fig. 4.3 / G.3: lambda_min on the approach to gamma_c.  A saddle-node precursor
    lambda ∝ (gamma_c - gamma)^{1/2} would give lambda(gamma_c-)/lambda(gamma_c - 1e-4) <=
    (1e-8 / 1e-4)^{1/2} = 1e-2 (gamma_c - gamma_c- <= Delta gamma_Th = 1e-8).  We assert the
    ratio is > 0.5 at every event (no precursor)."""
    rows = event_rows
    worst = min(r[1] for r in rows)
    record_claim("C16", measured={"min lambda(gamma_c-)/lambda(gamma_c - 1e-4)": worst,
                                  "events": len(rows)},
                 tolerance="> 0.5 (a sqrt precursor gives <= 1e-2)",
                 verdict="reproduced" if worst > 0.5 else "not reproduced",
                 figures=["fig_4_3", "fig_G_1"],
                 headline=f"lambda(gamma_c-)/lambda(gamma_c - 1e-4) >= {worst:.3f} at "
                          f"{len(rows)} events (a (gamma_c - gamma)^1/2 precursor: <= 0.01)",
                 thesis="no precursor of lambda_min below gamma_c (Fig. 4.3, App. G)",
                 scale=spec.scale, N=spec.n, samples=1)
    assert worst > 0.5


def test_C22_discontinuity_at_events(event_rows, spec):
    """Sec. 4.4: at gamma_c the eigenvalue jumps (the change over Delta gamma_Th = 1e-8 exceeds
    the smooth change over the 1e-4 before it) or contacts are created / broken, at every event
    of the 1e-8 branch."""
    rows = event_rows
    n_jump = sum(r[5] for r in rows)
    g0, _, lm, lp, nc, _ = rows[0]
    record_claim("C22", measured={"lambda_min at gamma_c- / gamma_c+ (first event)": [lm, lp],
                                  "contacts created + broken (first event)": nc,
                                  "events with a resolved jump or a contact change":
                                      [n_jump, len(rows)]},
                 tolerance="jump over Delta gamma_Th exceeds the smooth change over 1e-4, or "
                           "contacts change, at every event",
                 verdict="reproduced" if n_jump == len(rows) else "not reproduced",
                 figures=["fig_4_4", "fig_G_3"],
                 headline=f"first event gamma_c = {g0:.8f}: lambda_min {lm:.4e} -> {lp:.4e} "
                          f"over 1e-8, {nc} contacts created/broken; {n_jump} of {len(rows)} "
                          f"events jump or change contacts",
                 thesis="eigenvalues, eigenvectors and g jump at gamma_c; contacts change "
                        "(Sec. 4.4)", scale=spec.scale, N=spec.n, samples=1)
    assert n_jump == len(rows), (f"{len(rows) - n_jump} of {len(rows)} events without a "
                                 f"resolved jump or contact change")


def test_C18_err_along_path(spec, coarse):
    """App. F: Err (Eq. F.1) < 3e-16 along the path, for Eq. (4.10) without the projection.
    MEASURED: it does not hold for this kernel — without the projection xi_T acquires a normal
    component as contacts rotate (Err grows with strain); with the projection Err is round-off."""
    r0 = runs.coarse_run("harmonic_noproj", spec.n, spec.seed, spec.err_gamma_max)
    e0 = np.nanmax(r0.records["err"])
    e1 = np.nanmax(coarse.records["err"])
    print(f"C18: max Err without projection (gamma <= {spec.err_gamma_max}) = {e0:.3e}; "
          f"with projection (gamma <= {spec.gamma_max}) = {e1:.3e}")
    record_claim("C18", measured={"max Err without projection": float(e0),
                                  "max Err with projection": float(e1)},
                 tolerance="thesis: Err < 3e-16", verdict="not reproduced", figures=["fig_F_1"],
                 note="without the projection xi_T acquires a normal component as contacts rotate",
                 headline=f"max Err = {e0:.1e} without projection (gamma <= "
                          f"{spec.err_gamma_max:g}), {e1:.1e} with it",
                 thesis="|Err| < 3e-16 (Fig. F.1)", scale=spec.scale, N=spec.n, samples=1)
    assert e1 < 3e-16 * 4        # projected history: |xi.n|/|xi| is round-off (a few ulp)
    assert e0 > 1e-6             # the thesis's claim fails for the unprojected integral


def test_C19_jacobian_equals_hessian_only_without_history(coarse, spec):
    """App. I: the harmonic Jacobian equals the Hessian.  Measured along the path with the
    projection: max|J - H| is the history term n f_T^T / r, not round-off; at gamma = 0 (xi_T = 0
    right after friction is switched on) they agree exactly."""
    R = coarse.records
    assert R["jh_diff"][0] < 1e-14       # summation-order round-off only
    assert np.nanmax(R["jh_diff"][1:]) > 1e-6
    print(f"C19: max|J - H| at gamma = 0: {R['jh_diff'][0]:.1e}; along path: "
          f"{np.nanmax(R['jh_diff']):.3e} k_N; |g_H - g_J| max "
          f"{np.nanmax(np.abs(R['g_th'] - R['g_th_jac'])):.3e} k_N")
    record_claim("C19", measured={"max|J - H| at gamma = 0": float(R["jh_diff"][0]),
                                  "max|J - H| along the path": float(np.nanmax(R["jh_diff"])),
                                  "max|g_H - g_J|": float(np.nanmax(np.abs(R["g_th"] - R["g_th_jac"])))},
                 tolerance="round-off: 1e-14 at gamma = 0", verdict="partly reproduced",
                 note="equal only while xi_T = 0; along the path the projected history adds n f_T^T / r",
                 headline=f"max|J - H| = {R['jh_diff'][0]:.0e} at gamma = 0, "
                          f"{np.nanmax(R['jh_diff']):.1e} k_N along the path",
                 thesis="J = H (App. I)", scale=spec.scale, N=spec.n, samples=1)


@pytest.mark.parametrize("phi", [0.86, 0.88, 0.90])
def test_C20_linear_response_G0(phi, scale):
    """App. J.2 / Fig. J.1: G0 theory = simulation over k_T/k_N and phi, in every sample of the
    scale (quick: N = 64, one sample; paper: the thesis's five, N = 128), compared sample by
    sample (``thesis_repro.studies.appJ_g0.g0_table``: step 1e-7 and FIRE+Newton to F_Th;
    theory: exact-Jacobian and Hessian solves).
    Tolerance: O(dgamma) curvature |g'| dgamma with |g'| < 10 k_N (Fig. 4.7 scale) -> 1e-6 k_N,
    plus F_Th / (lambda_min dgamma) ~ 1e-14 / (1e-2 * 1e-7) = 1e-5 k_N."""
    from thesis_repro.studies.appJ_g0 import g0_table
    from thesis_repro.studies.scales import ch4_params
    c = ch4_params(scale)
    n, seeds = c["appj_n"], tuple(c["appj_seeds"])
    worst, worst_at = 0.0, None
    for s in seeds:
        T = g0_table(n, s)
        sel = np.isclose(T["phi"], phi)
        assert sel.any(), f"phi = {phi} not in the G0 table"
        for kt, gs, gh, gj in zip(T["kt"][sel], T["G_sim"][sel], T["G_hessian"][sel],
                                  T["G_jacobian"][sel]):
            print(f"C20 seed={s} phi={phi} kt={kt:g}: G0 sim {gs:.8f}, theory J {gj:.8f}, "
                  f"H {gh:.8f}")
            d = max(abs(gs - gj), abs(gs - gh))
            if d > worst:
                worst, worst_at = d, f"seed {s}, k_T/k_N = {kt:g}"
    record_claim("C20", measured={f"max |G0 sim - G0 theory| (phi={phi})": worst,
                                  f"at (seed, k_T/k_N) (phi={phi})": worst_at},
                 tolerance="2e-5 k_N (|g'| dgamma + F_Th/(lambda_min dgamma))",
                 verdict="reproduced" if worst < 2e-5 else "not reproduced", figures=["fig_J_1"],
                 headline=f"phi = {phi}: |G0_sim - G0_theory| <= {worst:.1e} k_N over k_T/k_N = "
                          f"1e-4..10 in each of {len(seeds)} sample(s) (Hessian and Jacobian)",
                 thesis="'perfect agreement' (Fig. J.1; 5 samples)", scale=scale, N=n,
                 samples=len(seeds))
    assert worst < 2e-5, f"max |G0 sim - G0 theory| = {worst:.2e} at (seed, kt) = {worst_at}"
