"""Preparation-path benchmarks (pytest-benchmark; run with --benchmark-only and
``--benchmark-timer time.process_time``): jammed compression increments of the thesis's path
(Phi = 1e-4, F_Th = 1e-14 after each, Hertz) from a jammed FB packing, relaxed by
relaxers.relax_frictionless with and without the factorization cache (chord steps with the last
Newton LU), and by the thesis's FIRE, in one run.  N = 128 always, N = 1024 with
THESIS_REPRO_BENCH_LARGE=1.

extra_info: increments, the largest residual reached (asserted < F_Th), the iterations (FIRE +
Newton), and max |Delta q| [d] of the final state against the thesis's FIRE path (the rigid
translation removed: FIRE does not conserve sum_i m_i q_i).
"""
import os

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.protocols import relax as rx
from thesis_repro.protocols.prepare import rescale_to

SIZES = [128] + ([1024] if os.environ.get("THESIS_REPRO_BENCH_LARGE") else [])
INCREMENTS = 20
_final = {}


def _path(p0, m, how):
    p = p0.copy()
    cache = rx.NewtonCache() if how == "fire+newton, cache" else None
    worst = 0.0
    its = 0
    for _ in range(INCREMENTS):
        rescale_to(p, p.phi + 1e-4)
        if how == "fire":
            st = rx.relax_frictionless(p, m, tr.F_TH, method="fire")
        else:
            st = rx.relax_frictionless(p, m, tr.F_TH, jammed=True, cache=cache)
        worst = max(worst, tr.residual(p, m))
        its += st.iterations
    return p, worst, its


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("how", ["fire", "fire+newton", "fire+newton, cache"])
def test_bench_jammed_increments(benchmark, packing_factory, n, how):
    m = tr.ContactModel("hertz")
    p0 = packing_factory(n, 0.86, seed=0)
    _path(p0, m, how)                                   # compile outside the timing
    out = benchmark.pedantic(lambda: _path(p0, m, how), rounds=1, iterations=1)
    p, worst, its = out
    _final[(n, how)] = p
    info = dict(increments=INCREMENTS, max_residual=worst, iterations=its)
    if (n, "fire") in _final:
        ref = _final[(n, "fire")]
        d = p.q[:, :2] - ref.q[:, :2]
        d -= (p.mass @ d) / p.mass.sum()
        info["max_dq_vs_fire"] = float(np.abs(d).max())
    benchmark.extra_info.update(info)
    assert worst < tr.F_TH


# --- the whole preparation path of the thesis ----------------------------------------------------

PATH_PHIS = (0.83, 0.84, 0.85, 0.86, 0.87, 0.88, 0.89, 0.90)
PATH_CASES = ([(128, "fire+newton"), (128, "fire")]
              + ([(1024, "fire+newton")] if os.environ.get("THESIS_REPRO_BENCH_LARGE") else []))


@pytest.mark.parametrize("normal", ["hertz", "hooke"])
@pytest.mark.parametrize("n,relaxer", PATH_CASES)
def test_bench_preparation_path(benchmark, n, relaxer, normal):
    """The thesis's path of Sec. 2.3.1 / SPEC §2: random start at phi = 0.6, Phi = 1e-4, every
    increment relaxed to F_Th = 1e-14, snapshots at phi = 0.83 ... 0.90; one seed, one round
    (CPU seconds with ``--benchmark-timer time.process_time``).  The thesis's FIRE at N = 1024
    costs more than 37 CPU-min (docs/relaxer-speed.md) and is not run here."""
    m = tr.ContactModel(normal)
    warm = tr.random_start(16, m, seed=0)
    tr.compress(warm, m, [0.9], increment=2e-2, relaxer=relaxer)    # compile outside timing
    counts = {}

    def on_inc(phi, st):
        counts[st.method] = counts.get(st.method, 0) + 1

    def path():
        counts.clear()
        p = tr.random_start(n, m, seed=1)
        return tr.compress(p, m, PATH_PHIS, increment=1e-4, relaxer=relaxer,
                           on_increment=on_inc)

    snaps = benchmark.pedantic(path, rounds=1, iterations=1)
    worst = max(tr.residual(p, m) for p, _ in snaps.values())
    benchmark.extra_info.update(dict(increments=sum(counts.values()), max_residual=worst,
                                     stages=dict(counts)))
    assert set(snaps) == set(PATH_PHIS) and worst < tr.F_TH
