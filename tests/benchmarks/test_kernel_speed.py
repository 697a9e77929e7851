"""Benchmarks of the kernel stages.

* one force evaluation and one velocity-Verlet step at N = 128, 1024, 4096, 16384 for the
  Hertz model with tangential history and contact dashpots (ns per particle reported, and the
  cost exponent in N fitted at the end of the session);
* one compression increment + FIRE to F_Th at N = 1024;
* preparation of an N = 1024 packing from 0.6 to 0.90 at Phi = 1e-3 and 1e-4 side by side
  (behind THESIS_REPRO_BENCH_PREP=1 because the 1e-4 run takes many minutes).

Run: ``pytest tests/benchmarks/test_kernel_speed.py --benchmark-only``.
Numba is warmed up outside the timed region in every benchmark.
"""
import os
import sys
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from numba import njit

import thesis_repro as tr
from thesis_repro.kernel.forces import force_kernel

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # tests/ (reference_loops)

SIZES = [128, 1024, 4096, 16384]
_RESULTS = {}


def _frictional(packing_factory, n):
    p = packing_factory(n)
    tr.switch_on_friction(p)
    # small random velocities so the dashpots and the history update do real work
    p.v[:] = 1e-4 * np.random.default_rng(1).standard_normal(p.v.shape)
    return p


@pytest.mark.parametrize("n", SIZES)
def test_force_evaluation(benchmark, packing_factory, n):
    model = tr.thesis_hertz(1.0)
    p = _frictional(packing_factory, n)
    tr.evaluate_forces(p, model, update=True)            # compile + build neighbor list
    benchmark.pedantic(tr.evaluate_forces, args=(p, model), kwargs={"update": True},
                       rounds=30, iterations=10, warmup_rounds=2)
    ns = benchmark.stats.stats.median / n * 1e9
    benchmark.extra_info.update(N=n, ns_per_particle=ns)
    _RESULTS[("force", n)] = ns


def _cpu_rounds(fns, rounds):
    """Interleaved CPU times (time.process_time) of several callables, ``rounds`` each, so
    that they share the same machine load; returns {name: [seconds, ...]}."""
    out = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            t0 = time.process_time()
            f()
            out[k].append(time.process_time() - t0)
    return out


@lru_cache(maxsize=None)
def _kernel_repeat(static_key):
    kern = force_kernel(static_key)

    @njit
    def many(k, q, v, dq, diam, gm, L, off, pi, pj, xi, touch, params, F, obs):
        for _ in range(k):
            kern(q, v, dq, diam, gm, L, off, 0.0, 0.0, pi, pj, xi, touch, params, True, F, obs)

    return many


@pytest.mark.parametrize("n", SIZES)
def test_verlet_step(benchmark, packing_factory, n):
    """One velocity-Verlet step (force included), Hertz + history + dashpots.

    The package's fused loop is benchmarked; in the same run, interleaved round by round, the
    unfused three-pass loop (tests/reference_loops.py, equal results to round-off) and the
    force kernel alone (caller's particle order) are timed in CPU seconds, so the before/after ratio and the share of the
    force kernel are measured under the same load (``extra_info``).
    """
    import thesis_repro.kernel.integrate as integ
    from reference_loops import reference_vv_loop

    model = tr.thesis_hertz(1.0)
    p = _frictional(packing_factory, n)
    tr.velocity_verlet(p, model, 0.01, 10)                # compile
    steps = 200
    p_ref, p_new = p.copy(), p.copy()
    fused = integ._vv_loop

    def run_reference(pp=p_ref, k=steps):
        integ._vv_loop = reference_vv_loop
        try:
            tr.velocity_verlet(pp, model, 0.01, k)
        finally:
            integ._vv_loop = fused

    def run_fused():
        tr.velocity_verlet(p_new, model, 0.01, steps)

    c = p.contacts
    kargs = (p.q, p.v, np.full((n, 3), 1e-9), p.diam, p.gmass, p.L, p.offset, c.pi, c.pj,
             c.xi.copy(), c.touch.copy(), model.params(), np.empty((n, 3)), np.zeros(4))
    many = _kernel_repeat(model.static_key)
    run_reference(p.copy(), 10)                           # compile
    many(1, *kargs)                                       # compile
    load0 = os.getloadavg()[0]
    cpu = _cpu_rounds({"reference": lambda: run_reference(), "fused": run_fused,
                       "kernel": lambda: many(steps, *kargs)}, rounds=5)
    # the fused loop sums each grain's pair forces in its memory order, the reference loop in
    # the caller's: equal to round-off, at most one coordinate rounding ulp(L) per step
    # accumulated linearly over the 5 x 200 steps of each
    dq_max = float(np.abs(p_ref.q - p_new.q).max())
    assert dq_max <= 5 * steps * np.spacing(p.L), dq_max

    def run():
        tr.velocity_verlet(p, model, 0.01, steps)

    benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    ns = benchmark.stats.stats.median / steps / n * 1e9
    per = {k: min(v) / steps / n * 1e9 for k, v in cpu.items()}
    benchmark.extra_info.update(
        N=n, steps=steps, ns_per_particle_step=ns, neighbor_builds=p.contacts.nbuild,
        cpu_ns_fused=per["fused"], cpu_ns_reference=per["reference"],
        cpu_ns_force_kernel=per["kernel"], speedup_vs_reference=per["reference"] / per["fused"],
        max_dq_vs_reference=dq_max,
        load_average=(load0, os.getloadavg()[0]))
    print(f"\nN={n}: fused {per['fused']:.1f}, unfused loop {per['reference']:.1f}, force "
          f"kernel alone {per['kernel']:.1f} ns per particle-step (CPU, min of 5; load "
          f"{load0:.1f}); wall median {ns:.1f}")
    _RESULTS[("step", n)] = ns


def test_cost_exponent(benchmark):
    """Fit cost ~ N^a for the step from 1024 to 16384 (needs the two benchmarks above)."""
    ns = [n for n in SIZES if ("step", n) in _RESULTS and n >= 1024]
    if len(ns) < 2:
        pytest.skip("run together with test_verlet_step (pytest selection left it out)")
    t = np.array([_RESULTS[("step", n)] * n for n in ns])
    a = np.polyfit(np.log(ns), np.log(t), 1)[0]
    benchmark.extra_info.update(step_cost_exponent=float(a), sizes=ns,
                                ns_per_particle_step=[_RESULTS[("step", n)] for n in ns])
    benchmark(lambda: None)
    print(f"\nstep cost exponent 1024..16384: {a:.3f}")


def test_compression_increment_fire(benchmark, packing_factory):
    """One increment Phi = 1e-4 from the phi = 0.90 packing, FIRE to F_Th = 1e-14 (N = 1024)."""
    model = tr.ContactModel("hertz")
    base = packing_factory(1024)
    tr.fire(base.copy(), model, 1e-14)                   # compile; base is at 1e-12 only
    tr.fire(base, model, 1e-14)
    stats = {}

    def run():
        p = base.copy()
        tr.rescale_to(p, base.phi + 1e-4)
        st = tr.fire(p, model, 1e-14)
        stats["it"], stats["res"], stats["ok"] = st.iterations, st.residual, st.converged

    benchmark.pedantic(run, rounds=3, iterations=1)
    benchmark.extra_info.update(N=1024, fire_iterations=stats["it"], residual=stats["res"],
                                converged=stats["ok"])


@pytest.mark.skipif(os.environ.get("THESIS_REPRO_BENCH_PREP") != "1",
                    reason="long (minutes): set THESIS_REPRO_BENCH_PREP=1 to run")
@pytest.mark.parametrize("increment", [1e-3, 1e-4])
def test_prepare_1024(benchmark, increment):
    """Preparation 0.6 -> 0.90 at N = 1024, Phi = 1e-3 vs 1e-4, every increment to F_Th."""
    model = tr.ContactModel("hertz")
    tr.random_start(16, model, seed=0)                   # compile
    info = {}

    def run():
        p = tr.random_start(1024, model, seed=0)
        snaps = tr.compress(p, model, [0.90], increment=increment)
        info["phi"] = snaps[0.90][0].phi

    benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(N=1024, increment=increment)
