"""Chapter 4 benchmarks (pytest-benchmark; skipped by default, run with --benchmark-only).

One AQS strain step from an FB state of the harmonic model (k_T/k_N = 1, phi = 0.90, Delta gamma =
1e-4): relaxation to F_Th = 1e-14 + theory g (Hessian sparse solve) + lambda_min, for each relaxer
of thesis_repro.relaxers; theory g by eigen-expansion vs sparse solve; lambda_min by dense eigh vs
shift-invert ARPACK.  N = 128 always, N = 1024 with THESIS_REPRO_BENCH_LARGE=1 (its start packing,
ch4_runs.start_packing, takes minutes to prepare once).

extra_info: converged, residual, iterations, and the accuracy against the FIRE+Newton reference
(max |Delta q| [d], also after removing the rigid translation, |Delta sigma| [k_N]) or between the two solvers (|Delta g|, |Delta lambda|).
The damped dynamics (the thesis's relaxer) is capped at DAMPED_CAP steps: it does not reach 1e-14
there (see relaxers.py); the benchmark reports the residual it did reach.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro import ch4, ch4_runs as runs
from thesis_repro.relaxers import relax_to_fb

SIZES = [128] + ([1024] if os.environ.get("THESIS_REPRO_BENCH_LARGE") else [])
DAMPED_CAP = 200_000
MODEL = tr.thesis_harmonic(1.0)
_cache = {}


def _start(n):
    if n not in _cache:
        p = runs.start_packing("harmonic", n, 1)
        ref = p.copy()
        tr.step_strain(ref, 1e-4)
        st = relax_to_fb(ref, MODEL, tr.F_TH, method="fire+newton")
        assert st.converged
        _cache[n] = (p, ref)
    return _cache[n]


def _step(p, method):
    q = p.copy()
    tr.step_strain(q, 1e-4)
    st = relax_to_fb(q, MODEL, tr.F_TH, method=method, damped_max_steps=DAMPED_CAP)
    g = ch4.rigidity(q, MODEL, matrix="hessian")
    lam = ch4.lambda_min(q, MODEL)
    return q, st, g, lam


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["fire+newton", "fire", "newton", "damped"])
def test_bench_aqs_step(benchmark, n, method):
    p, ref = _start(n)
    q, st, g, lam = benchmark.pedantic(lambda: _step(p, method), rounds=1, iterations=1)
    d = q.q - ref.q
    # FIRE's velocity mixing does not conserve momentum, so FIRE states can differ from the
    # momentum-conserving damped dynamics / Newton by a rigid translation (seen: ~3e-7 d in y)
    d[:, :2] -= (q.mass @ d[:, :2]) / q.mass.sum()
    benchmark.extra_info.update(max_dq_mod_translation=float(np.abs(d).max()),
        converged=bool(st.converged), residual=float(st.residual), iterations=int(st.iterations),
        relaxer=st.method, max_dq_vs_fire_newton=float(np.abs(q.q - ref.q).max()),
        dsigma_vs_fire_newton=float(abs(ch4.stress(q, MODEL) - ch4.stress(ref, MODEL))),
        g=float(g), lambda_min=float(lam))
    if method != "damped":
        assert st.converged and st.residual < tr.F_TH


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["solve", "eig"])
def test_bench_theory_g(benchmark, n, method):
    _, ref = _start(n)
    other = "eig" if method == "solve" else "solve"
    g = benchmark.pedantic(lambda: ch4.rigidity(ref, MODEL, matrix="hessian", method=method),
                           rounds=3 if n <= 128 else 1, iterations=1)
    g2 = ch4.rigidity(ref, MODEL, matrix="hessian", method=other)
    benchmark.extra_info.update(g=float(g), abs_diff_other_method=float(abs(g - g2)))
    # solve and eigen-expansion are the same linear algebra: agree to ~1e-10 relative (the
    # eigen-expansion drops lambda <= 1e-12 modes, whose overlap with |b> is round-off)
    assert abs(g - g2) < 1e-8 * max(1.0, abs(g))


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["dense", "shift-invert"])
def test_bench_lambda_min(benchmark, n, method):
    _, ref = _start(n)
    other = "shift-invert" if method == "dense" else "dense"
    lam = benchmark.pedantic(lambda: ch4.lambda_min(ref, MODEL, method=method),
                             rounds=3 if n <= 128 else 1, iterations=1)
    lam2 = ch4.lambda_min(ref, MODEL, method=other)
    benchmark.extra_info.update(lambda_min=float(lam), abs_diff_other_method=float(abs(lam - lam2)))
    # ARPACK shift-invert converges eigenvalues to ~1e-12 relative (tol = 0 -> machine precision)
    assert abs(lam - lam2) < 1e-9 * abs(lam2)
