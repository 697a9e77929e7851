"""Chapter 3 benchmarks (pytest-benchmark; skipped by default, run with --benchmark-only).

* G_NA by eigen-expansion (dense eigh of M^{-1/2} J M^{-1/2}) vs sparse direct solve (splu),
  N = 128, 512 (and 1024 with THESIS_REPRO_BENCH_LARGE=1): time, and |difference| in extra_info.
* eigh vs eig on the same symmetric J (N = 128).
* full DOS pipeline (modes.spectrum: eigen-decomposition + psi + p_n) vs the bare LAPACK call.
"""
import os

import numpy as np
import pytest
import scipy.linalg as sla

from thesis_repro import ch3, matrices as mx, modes as md, rigidity as rg
from thesis_repro.model import thesis_hertz

SIZES = [128, 512] + ([1024] if os.environ.get("THESIS_REPRO_BENCH_LARGE") else [])
_cache = {}


def _setup(n, kt=1.0):
    if (n, kt) not in _cache:
        p0 = ch3.prepare_packings(n, [0.90], [1], increment=1e-2, tol_intermediate=1e-10)
        p = ch3.with_friction(p0[(1, 0.90)])
        d = rg.derivatives(p, thesis_hertz(kt), normal_part=False)
        _cache[(n, kt)] = (p, d)
    return _cache[(n, kt)]


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("method", ["sparse_direct", "eigen_expansion"])
def test_bench_gna(benchmark, n, method):
    p, d = _setup(n)
    mass = p.gmass.ravel()
    ref = rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass).G_NA
    if method == "sparse_direct":
        f = lambda: rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass).G_NA  # noqa: E731
    else:
        f = lambda: rg.nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass).G_NA  # noqa: E731
    g = benchmark.pedantic(f, rounds=3 if n <= 512 else 1, iterations=1)
    benchmark.extra_info.update(N=n, G_NA=g, rel_diff_vs_direct=abs(g - ref) / abs(ref))


@pytest.mark.parametrize("solver", ["eigh", "eig"])
def test_bench_eigh_vs_eig(benchmark, solver):
    p, d = _setup(128)
    J = d["J"].toarray()
    m = md.mass_vector(p)
    mo = benchmark.pedantic(lambda: md.eigenmodes(J, m, symmetric=(solver == "eigh")),
                            rounds=3, iterations=1)
    ref = md.eigenmodes(J, m, symmetric=True)
    benchmark.extra_info.update(
        N=128, residual=mo.residual,
        max_abs_eigenvalue_diff=float(np.abs(np.sort(np.real(mo.lam)) - ref.lam).max()))


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("what", ["pipeline", "bare_lapack"])
def test_bench_dos_pipeline(benchmark, n, what):
    p, d = _setup(n)
    J = d["J"].toarray()
    m = md.mass_vector(p)
    if what == "pipeline":
        f = lambda: md.spectrum(J, m)  # noqa: E731
    else:
        s = 1 / np.sqrt(m)
        A = 0.5 * (J + J.T) * s[:, None] * s[None, :]
        f = lambda: sla.eigh(A, driver="evd", check_finite=False)  # noqa: E731
    benchmark.pedantic(f, rounds=3 if n <= 512 else 1, iterations=1)
    benchmark.extra_info.update(N=n)
