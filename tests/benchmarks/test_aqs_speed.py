"""Chapter 4 benchmarks (pytest-benchmark; skipped by default, run with --benchmark-only).

One AQS strain step from an FB state of the harmonic model (k_T/k_N = 1, phi = 0.90, Delta gamma =
1e-4): relaxation to F_Th = 1e-14 + theory g (Hessian sparse solve) + lambda_min, for each relaxer
of thesis_repro.protocols.relax; theory g by eigen-expansion vs sparse solve; lambda_min by dense eigh vs
shift-invert ARPACK; the analysis of one state with and without shared factorizations; the
driver's own step (``run_aqs``: FIRE+Newton, g from the Hessian and the Jacobian, lambda_min,
the factorizations shared), which the relaxer comparison above does not time.  N = 128
always, N = 1024 with THESIS_REPRO_BENCH_LARGE=1 (its start packing, ch4_runs.start_packing, is
prepared once).  CPU time: run with ``--benchmark-timer time.process_time`` (the machine is
shared; wall time counts the other processes).

extra_info: converged, residual, iterations, and the accuracy against two references, the
FIRE+Newton state and the damped-dynamics state (the thesis's relaxer, Sec. 2.3.2): max |Delta q|
[d] raw and after removing the rigid translation, |Delta sigma| [k_N]; or between the two solvers
(|Delta g|, |Delta lambda|).

Why the rigid translation is removed: F~ depends on the relative positions r_ij (nearest
Lees–Edwards image) and on xi_T, and a uniform translation of all grains changes neither (dr_ij =
0, so the kernel's history increment is zero). A translation is an exact zero mode (Eq. 4.33's
lambda = 0 pair, C21): the FB state is defined only up to it. Damped dynamics and Newton (step
projected to zero mean mass-weighted displacement) keep sum_i m_i q_i fixed; FIRE's velocity mixing
v <- (1 - a) v + a |v| F^ does not (sum_i m_i F_i != 0 for bidisperse masses), so FIRE states sit
~3e-7 d away from them along the translation, which has no physical content.  What remains after
removing it is the path dependence of the tangential history (Eq. 4.10 integrates along the
relaxation path, relaxers.py), of second order in the relaxation displacement: measured at N = 128
(seed 1), FIRE+Newton vs Newton modulo translation 2.6e-10 / 2.6e-12 / 3.7e-14 d after strain
steps of 1e-4 / 1e-5 / 1e-6 (~ Delta gamma^2), the translation 3.4e-7 / 3.4e-8 / 3.4e-9 d
(~ Delta gamma).

The damped dynamics does not reach F_Th = 1e-14: it stalls at 5e-14 .. 9e-14 (consistent with
round-off of the position update, whose increment dt * v ~ dt F / (eta m) is there ~1 ulp of
|q| ~ L ~ 10 d), so the timed damped step is capped at DAMPED_CAP steps and reports the residual
it reached.  Stalled, it does not stay put: measured after a 1e-5 strain step at N = 128, its
distance from the Newton state (modulo translation) grows linearly with the steps: 1.8e-11 d
after 5e4 steps, 1.3e-10 after 2e5 (run in chunks of 5e4), 3.4e-10 after 4e5 (one run); mostly
the rotational coordinates of grains with 3-4 contacts.  The damped reference state of the
comparison is therefore the one at which it *converges*, the first state with
|F~| < DAMPED_TOL = 1e-13 (the tolerance it reaches); there the displacement its residual leaves
is <= DAMPED_TOL / lambda_min ~ 1e-12 d.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.studies import ch4_aqs as runs
from thesis_repro.analysis import rigidity as rg
from thesis_repro.protocols.relax import relax_to_fb

SIZES = [128] + ([1024] if os.environ.get("THESIS_REPRO_BENCH_LARGE") else [])
DAMPED_CAP = 200_000
DAMPED_TOL = 1e-13      # what the damped dynamics reaches (module docstring)
MODEL = tr.thesis_harmonic(1.0)
_cache = {}



def _sym(p):
    """Symmetrised shear stress of Eq. (4.15) from the kernel [k_N]."""
    return tr.shear_stress(p, MODEL, symmetrized=True)

def _start(n):
    if n not in _cache:
        p = runs.start_packing("harmonic", n, 1)
        ref = p.copy()
        tr.step_strain(ref, 1e-4)
        st = relax_to_fb(ref, MODEL, tr.F_TH, method="fire+newton")
        assert st.converged
        _cache[n] = (p, ref)
    return _cache[n]


def _damped_ref(n):
    """The damped-dynamics state of the same strain step at its convergence |F~| < DAMPED_TOL
    (computed once per N)."""
    key = ("damped", n)
    if key not in _cache:
        p, _ = _start(n)
        q = p.copy()
        tr.step_strain(q, 1e-4)
        st = relax_to_fb(q, MODEL, DAMPED_TOL, method="damped", damped_max_steps=DAMPED_CAP)
        # not asserted: at N = 1024 the damped dynamics does not reach DAMPED_TOL within
        # DAMPED_CAP steps (measured 1.8e-13 after 2e5); the comparison is then against its
        # last state and extra_info says so (damped_converged = False)
        _cache[key] = (q, st)
    return _cache[key]


def _mod_translation(p, d):
    """Displacement difference with its mass-weighted mean (the rigid translation) removed."""
    d = d.copy()
    d[:, :2] -= (p.mass @ d[:, :2]) / p.mass.sum()
    return d


def _step(p, method):
    q = p.copy()
    tr.step_strain(q, 1e-4)
    st = relax_to_fb(q, MODEL, tr.F_TH, method=method, damped_max_steps=DAMPED_CAP)
    g = rg.rigidity(q, MODEL, matrix="hessian", stress="sym").G
    lam = rg.lambda_min(q, MODEL)
    return q, st, g, lam


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["fire+newton", "fire", "newton", "damped"])
def test_bench_aqs_step(benchmark, n, method):
    p, ref = _start(n)
    rounds = 1 if method == "damped" else (10 if n <= 128 else 3)
    q, st, g, lam = benchmark.pedantic(lambda: _step(p, method), rounds=rounds, iterations=1,
                                       warmup_rounds=0 if method == "damped" else 1)
    dref, dst = _damped_ref(n)
    d = q.q - ref.q
    dd = q.q - dref.q
    benchmark.extra_info.update(
        converged=bool(st.converged), residual=float(st.residual), iterations=int(st.iterations),
        relaxer=st.method,
        max_dq_vs_fire_newton=float(np.abs(d).max()),
        max_dq_vs_fire_newton_mod_translation=float(np.abs(_mod_translation(q, d)).max()),
        dsigma_vs_fire_newton=float(abs(_sym(q) - _sym(ref))),
        max_dq_vs_damped=float(np.abs(dd).max()),
        max_dq_vs_damped_mod_translation=float(np.abs(_mod_translation(q, dd)).max()),
        dsigma_vs_damped=float(abs(_sym(q) - _sym(dref))),
        damped_residual=float(dst.residual), damped_converged=bool(dst.converged),
        damped_dq_floor=float(dst.residual / lam),
        g=float(g), lambda_min=float(lam))
    if method != "damped":
        assert st.converged and st.residual < tr.F_TH


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["solve", "eig"])
def test_bench_theory_g(benchmark, n, method):
    _, ref = _start(n)
    other = "eig" if method == "solve" else "solve"
    g = benchmark.pedantic(lambda: rg.rigidity(ref, MODEL, matrix="hessian", method=method,
                                               stress="sym").G,
                           rounds=3 if n <= 128 else 1, iterations=1)
    g2 = rg.rigidity(ref, MODEL, matrix="hessian", method=other, stress="sym").G
    benchmark.extra_info.update(g=float(g), abs_diff_other_method=float(abs(g - g2)))
    # solve and eigen-expansion are the same linear algebra: agree to ~1e-10 relative (the
    # eigen-expansion drops lambda <= 1e-12 modes, whose overlap with |b> is round-off)
    assert abs(g - g2) < 1e-8 * max(1.0, abs(g))


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["dense", "shift-invert"])
def test_bench_lambda_min(benchmark, n, method):
    _, ref = _start(n)
    other = "shift-invert" if method == "dense" else "dense"
    lam = benchmark.pedantic(lambda: rg.lambda_min(ref, MODEL, method=method),
                             rounds=3 if n <= 128 else 1, iterations=1)
    lam2 = rg.lambda_min(ref, MODEL, method=other)
    benchmark.extra_info.update(lambda_min=float(lam), abs_diff_other_method=float(abs(lam - lam2)))
    # ARPACK shift-invert converges eigenvalues to ~1e-12 relative (tol = 0 -> machine precision)
    assert abs(lam - lam2) < 1e-9 * abs(lam2)


DRIVER_STEPS = 20


@pytest.mark.parametrize("n", SIZES)
def test_bench_aqs_driver_step(benchmark, n):
    """The AQS step as the driver takes it (``run_aqs`` with the default config: strain step
    1e-4, FIRE+Newton to F_Th, g from the Hessian and from the Jacobian, lambda_min, the
    factorizations shared), DRIVER_STEPS accepted steps from the start packing; the time is per
    trial step.  extra_info: trials, events, the largest residual of the accepted states."""
    from thesis_repro.protocols import aqs
    p, _ = _start(n)
    cfg = aqs.AQSConfig(gamma_max=DRIVER_STEPS * 1e-4)
    aqs.run_aqs(p, MODEL, aqs.AQSConfig(gamma_max=2e-4))          # compile outside the timing
    out = {}

    def run():
        out["r"] = aqs.run_aqs(p, MODEL, cfg)

    benchmark.pedantic(run, rounds=3 if n <= 128 else 1, iterations=1)
    r = out["r"]
    benchmark.extra_info.update(
        trials=int(r.trials), events=len(r.events),
        max_residual=float(np.nanmax(r.records["residual"])),
        per_trial_s=float(benchmark.stats.stats.median / r.trials))
    assert r.finished and np.nanmax(r.records["residual"]) < tr.F_TH


def _analysis(q, st, shared):
    """analyze_state with the shared factorizations (the driver's path) or with a fresh LU for
    every solve (jacobian_factor withheld; lambda_min's LU not reused)."""
    from thesis_repro.protocols import aqs
    cfg = aqs.AQSConfig()
    if shared:
        return aqs.analyze_state(q, MODEL, cfg, jacobian_factor=getattr(st, "jacobian_factor",
                                                                        None))
    g_th = rg.rigidity(q, MODEL, matrix="hessian", stress="sym").G
    g_j = rg.rigidity(q, MODEL, matrix="jacobian", stress="sym").G
    lam = rg.lambda_min(q, MODEL)
    return dict(g_th=g_th, g_th_jac=g_j, lambda_min=lam)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("shared", [True, False], ids=["shared-LU", "fresh-LU"])
def test_bench_aqs_analysis(benchmark, n, shared):
    """The analysis of one AQS state (g Hessian + g Jacobian + lambda_min) with and without
    shared factorizations; extra_info: the differences of g and lambda_min from the other."""
    p, _ = _start(n)
    q = p.copy()
    tr.step_strain(q, 1e-4)
    st = relax_to_fb(q, MODEL, tr.F_TH)
    ob = benchmark.pedantic(lambda: _analysis(q, st, shared), rounds=5 if n <= 128 else 2,
                            iterations=1)
    other = _analysis(q, st, not shared)
    benchmark.extra_info.update(
        dg_th=float(abs(ob["g_th"] - other["g_th"])),
        dg_th_jac=float(abs(ob["g_th_jac"] - other["g_th_jac"])),
        dlambda_rel=float(abs(ob["lambda_min"] - other["lambda_min"]) / abs(other["lambda_min"])))
    # same linear algebra to round-off: condition number ~1e3 times eps for g; ARPACK's
    # convergence to machine precision of the shift-inverted spectrum for lambda_min
    assert abs(ob["g_th"] - other["g_th"]) < 1e-12
    assert abs(ob["g_th_jac"] - other["g_th_jac"]) < 1e-12
    assert abs(ob["lambda_min"] - other["lambda_min"]) < 1e-10 * abs(other["lambda_min"])


# --- preparation path near jamming: the thesis's FIRE vs relaxers.relax_frictionless -----------

def _prep_start(n):
    """Hertz packing on the thesis's path (Phi = 1e-4, F_Th after every increment, fast
    relaxer) at phi = 0.82, just below jamming (computed once per N)."""
    key = ("prep", n)
    if key not in _cache:
        m = tr.ContactModel("hertz")
        p = tr.random_start(n, m, seed=1)
        _cache[key] = tr.compress(p, m, [0.82], increment=1e-4, relaxer="fire+newton")[0.82][0]
    return _cache[key]


PREP_CASES = [(128, "fire+newton"), (128, "fire")] + (
    [(1024, "fire+newton")] if os.environ.get("THESIS_REPRO_BENCH_LARGE") else [])


@pytest.mark.parametrize("n,relaxer", PREP_CASES)
def test_bench_prep_through_jamming(benchmark, n, relaxer):
    """The 400 increments phi = 0.82 -> 0.86 of the thesis's path (Phi = 1e-4, F_Th after every
    increment), where the cost of the preparation concentrates (docs/relaxer-speed.md), with
    each relaxer from the same state.  extra_info: FIRE + Newton iterations, the largest
    residual reached, and Z and pressure of the phi = 0.86 snapshot."""
    from thesis_repro.analysis.contacts import contact_geometry
    m = tr.ContactModel("hertz")
    p0 = _prep_start(n)
    log = []

    def run():
        log.clear()
        p = p0.copy()
        snap = tr.compress(p, m, [0.86], increment=1e-4, relaxer=relaxer,
                           on_increment=lambda phi, st: log.append(st))[0.86][0]
        return snap

    snap = benchmark.pedantic(run, rounds=1, iterations=1)
    g = contact_geometry(snap, m)
    benchmark.extra_info.update(
        increments=len(log), iterations=int(sum(s.iterations for s in log)),
        max_residual=float(max(s.residual for s in log)),
        Z=float(2 * g.i.size / snap.n),
        pressure=float(np.sum(g.xn ** 1.5 * g.r) / (2 * snap.L ** 2)))
    assert all(s.converged and s.residual < tr.F_TH for s in log)
