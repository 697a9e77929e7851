"""Benchmarks of the kernel stages (issue 2, item 9).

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

import numpy as np
import pytest

import thesis_repro as tr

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


@pytest.mark.parametrize("n", SIZES)
def test_verlet_step(benchmark, packing_factory, n):
    model = tr.thesis_hertz(1.0)
    p = _frictional(packing_factory, n)
    tr.velocity_verlet(p, model, 0.01, 10)                # compile
    steps = 200

    def run():
        tr.velocity_verlet(p, model, 0.01, steps)

    benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    ns = benchmark.stats.stats.median / steps / n * 1e9
    benchmark.extra_info.update(N=n, steps=steps, ns_per_particle_step=ns,
                                neighbor_builds=p.contacts.nbuild)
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
