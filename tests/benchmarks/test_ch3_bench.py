"""Chapter 3 benchmarks (pytest-benchmark, skipped by default).

Run: ``OPENBLAS_NUM_THREADS=1 python -m pytest tests/benchmarks/test_ch3_bench.py
--benchmark-only -p no:randomly`` (``THESIS_REPRO_BENCH_LARGE=1`` adds the N = 4096
eigen-expansion: a 12288 x 12288 dense eigh, ~10 CPU-minutes and ~5 GiB).

Packings (stated again in every ``extra_info["packing"]``):

* N = 128, 512, 1024: ``tests/benchmarks/conftest.jammed_packing(n)`` — a genuine frictionless
  Hertz FB packing at phi = 0.90 (seed 0; increments 1e-2 relaxed to 1e-8, snapshot to 1e-12),
  prepared in ~1 min at N = 1024 and cached on disk.
* N = 4096, 16384: :func:`thesis_repro.studies.appX_atlas.tile_packing` of the N = 1024 packing, 2 x 2 and
  4 x 4.  A genuine N >= 4096 Hertz preparation takes many minutes.  The
  tile is an exact FB state whose G equals the N = 1024 one (checked below); its spectrum is the
  N = 1024 one with 4- / 16-fold degenerate copies plus Bloch modes, so it is a valid *solver*
  benchmark (same sparsity per row, 4x / 16x the size), not a new physical sample.

Friction is switched on (k_T/k_N = 1, theta = 0, xi_T = 0), so J is symmetric and the
eigen-expansion uses ``eigh``.  Times are CPU seconds (``time.process_time``, one BLAS thread)
recorded in ``extra_info`` next to pytest-benchmark's wall times, because up to 7 processes share
2 cores; ratios are taken between alternatives timed in the same test, interleaved.

Targets: sparse solve at N = 1024 >= 300x faster than the eigen-expansion and equal to
1e-8 relative; N = 16384 in < 2 s including assembly; DOS pipeline (modes.spectrum) <= 1.2x the
bare LAPACK call on the same matrix at N = 1024.  The benchmarks record the numbers and do not
assert timings (COMMON rules); the accuracy is asserted.
"""
import os
import time

import numpy as np
import pytest
import scipy.linalg as sla

from thesis_repro.analysis import modes as md, rigidity as rg
from thesis_repro.studies.appX_atlas import tile_packing
from thesis_repro.studies.ch3_spectra import with_friction
from thesis_repro.kernel.model import thesis_hertz

LARGE = bool(os.environ.get("THESIS_REPRO_BENCH_LARGE"))
MODEL = thesis_hertz(1.0)
GENUINE = (128, 512, 1024)
TILED = {4096: 2, 16384: 4}
_cache = {}


def packing_for(n, jammed_packing):
    """(frictional packing, description) for N = n (see module docstring);
    ``jammed_packing`` is the ``packing_factory`` fixture of tests/benchmarks/conftest.py."""
    if n in GENUINE:
        return with_friction(jammed_packing(n)), f"jammed_packing({n}), phi 0.90, seed 0"
    reps = TILED[n]
    return (with_friction(tile_packing(jammed_packing(1024), reps)),
            f"tile_packing(jammed_packing(1024), {reps}) = {reps}x{reps} copies")


def prepared(n, factory):
    if n not in _cache:
        p, desc = packing_for(n, factory)
        _cache[n] = (p, desc, rg.derivatives(p, MODEL, normal_part=False))
    return _cache[n]


def cpu(f, rounds):
    """(result, min CPU seconds over ``rounds`` calls)."""
    best = np.inf
    for _ in range(rounds):
        t = time.process_time()
        out = f()
        best = min(best, time.process_time() - t)
    return out, best


def load():
    return os.getloadavg()[0]


# --- G_NA: eigen-expansion vs sparse direct solve ------------------------------------------------

@pytest.mark.parametrize("n", [128, 512, 1024, 4096])
def test_bench_gna_sparse(benchmark, packing_factory, n):
    """Sparse direct solve of J u = b (Eq. 3.33) given J, b, s; G_NA = s . u."""
    p, desc, d = prepared(n, packing_factory)
    mass = p.gmass.ravel()
    f = lambda: rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass)  # noqa: E731
    r = benchmark.pedantic(f, rounds=5, iterations=1, warmup_rounds=1)
    _, t_cpu = cpu(f, 5)
    benchmark.extra_info.update(N=n, packing=desc, G_NA=r.G_NA, residual=r.residual,
                                cpu_s=t_cpu, load=load(),
                                blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"))
    # LU backward error: a few eps cond-free relative residual; 1e-10 is the solver's own check
    assert r.residual < 1e-10


@pytest.mark.parametrize("n", [128, 512, 1024] + ([4096] if LARGE else []))
def test_bench_gna_eigen_vs_sparse(benchmark, packing_factory, n):
    """Eigen-expansion (dense eigh of M^{-1/2} J M^{-1/2} + mode sum, Eq. 3.40) timed by
    pytest-benchmark; the sparse solve is re-timed in the same test (CPU seconds, interleaved)
    for the speed-up ratio, and the two G_NA are compared."""
    p, desc, d = prepared(n, packing_factory)
    mass = p.gmass.ravel()
    fe = lambda: rg.nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass)  # noqa: E731
    fs = lambda: rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass)  # noqa: E731
    rounds = 3 if n <= 512 else 1
    t_e = np.inf
    box = {}

    def timed_eigen():
        nonlocal t_e
        t = time.process_time()
        box["e"] = fe()
        t_e = min(t_e, time.process_time() - t)
        return box["e"]

    benchmark.pedantic(timed_eigen, rounds=rounds, iterations=1)
    e = box["e"]
    s, t_s = cpu(fs, 7)
    rel = abs(e.G_NA - s.G_NA) / abs(s.G_NA)
    benchmark.extra_info.update(
        N=n, packing=desc, G_NA_eigen=e.G_NA, G_NA_sparse=s.G_NA, rel_diff=rel,
        eig_residual=e.eig_residual, n_excluded=e.n_excluded, cpu_eigen_s=t_e,
        cpu_sparse_s=t_s, speedup=t_e / t_s, load=load(),
        blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"))
    print(f"N={n}: eigen {t_e:.3f} s, sparse {t_s * 1e3:.2f} ms CPU, ratio {t_e / t_s:.0f}, "
          f"rel diff {rel:.2e}, load {load():.1f}")
    # target 1e-8: both are backward-stable solves of the same system on the zero-mode
    # complement; their difference is eps cond(J) (~1e-12 at these N)
    assert rel < 1e-8


def test_bench_sparse_16384_with_assembly(benchmark, packing_factory):
    """N = 16384 (4x4 tile of the N = 1024 packing) from positions to G: neighbour list,
    Jacobian, b, s, G_A assembly and the sparse solve (target < 2 s)."""
    base = packing_factory(1024)
    ref_p, _, ref_d = prepared(1024, packing_factory)
    ref = ref_d["GA"] + rg.nonaffine_direct(ref_d["J"], ref_d["b"], ref_d["s"],
                                            mass=ref_p.gmass.ravel()).G_NA
    def fresh():   # a new tiled packing per round: its neighbour list is built inside run()
        return (with_friction(tile_packing(base, 4)),), {}

    times = {}

    def run(p):
        t0 = time.process_time()
        p.ensure_contacts()
        t1 = time.process_time()
        d = rg.derivatives(p, MODEL, normal_part=False)
        t2 = time.process_time()
        r = rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=p.gmass.ravel())
        t3 = time.process_time()
        for k, v in (("neighbours", t1 - t0), ("assembly", t2 - t1), ("solve", t3 - t2),
                     ("total", t3 - t0)):
            times[k] = min(times.get(k, np.inf), v)
        return d["GA"] + r.G_NA

    G = benchmark.pedantic(run, setup=fresh, rounds=3, iterations=1)
    rel = abs(G - ref) / abs(ref)
    benchmark.extra_info.update(N=16384, packing="tile_packing(jammed_packing(1024), 4)",
                                G=G, G_ref_N1024=ref, rel_diff=rel,
                                **{f"cpu_{k}_s": v for k, v in times.items()}, load=load(),
                                blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"))
    print(f"N=16384: {times} (CPU s), G rel diff to N=1024 {rel:.1e}, load {load():.1f}")
    # the tile's response is the periodic repetition of the original's: same G up to the
    # round-off of the shifted coordinates (~eps L' / xi_N) and of the solves; 1e-8
    assert rel < 1e-8


# --- eigh vs eig ---------------------------------------------------------------------------------

@pytest.mark.parametrize("solver", ["eigh", "eig"])
def test_bench_eigh_vs_eig(benchmark, packing_factory, solver):
    p, desc, d = prepared(128, packing_factory)
    J = d["J"]
    m = md.mass_vector(p)
    mo = benchmark.pedantic(lambda: md.eigenmodes(J, m, symmetric=(solver == "eigh")),
                            rounds=3, iterations=1)
    ref = md.eigenmodes(J, m, symmetric=True)
    benchmark.extra_info.update(
        N=128, packing=desc, residual=mo.residual,
        max_abs_eigenvalue_diff=float(np.abs(np.sort(np.real(mo.lam)) - ref.lam).max()))


# --- DOS pipeline overhead -----------------------------------------------------------------------

@pytest.mark.parametrize("n", [128, 512, 1024])
def test_bench_dos_pipeline(benchmark, packing_factory, n):
    """modes.spectrum (symmetry test, mass scaling, eigh with vectors, residual, psi, p_n) on the
    sparse J vs the bare LAPACK call scipy.linalg.eigh(A, driver='evd') on the prepared
    A = M^{-1/2} (J + J^T)/2 M^{-1/2}: CPU ratio of the minima over interleaved rounds."""
    p, desc, d = prepared(n, packing_factory)
    J = d["J"]
    m = md.mass_vector(p)
    s = 1 / np.sqrt(m)
    Jd = J.toarray()
    A = 0.5 * (Jd + Jd.T) * s[:, None] * s[None, :]
    del Jd
    bare = lambda: sla.eigh(A, driver="evd", check_finite=False)  # noqa: E731
    pipe = lambda: md.spectrum(J, m)  # noqa: E731
    rounds = 3 if n <= 512 else 2
    t_b = t_p = np.inf
    for _ in range(rounds):
        _, tb = cpu(bare, 1)
        out, tp = cpu(pipe, 1)
        t_b, t_p = min(t_b, tb), min(t_p, tp)
    spec = benchmark.pedantic(pipe, rounds=1, iterations=1)[0]
    lam_bare = bare()[0]
    benchmark.extra_info.update(N=n, packing=desc, cpu_pipeline_s=t_p, cpu_bare_eigh_s=t_b,
                                overhead=t_p / t_b, residual=spec.residual, load=load(),
                                blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"))
    print(f"N={n}: pipeline {t_p:.3f} s, bare eigh {t_b:.3f} s CPU, overhead {t_p / t_b:.3f}, "
          f"load {load():.1f}")
    # same matrix, same LAPACK driver: eigenvalues equal to a few eps max|lambda| (1e-12 rel)
    assert np.abs(np.sort(spec.lam) - lam_bare).max() <= 1e-12 * np.abs(lam_bare).max()
    assert spec.residual < 1e-9
