"""Benchmark of the velocity-Verlet convergence orders (Chapter 2, claim C1).

For the conservative (Hertz normal only) and the dissipative (Chapter 3 model: Hertz +
Hertz-scaled tangential spring + contact dashpots) two-disk contacts of
:mod:`thesis_repro.studies.verlet_accuracy`, each benchmark times the package's integrator
(:func:`thesis_repro.velocity_verlet`) from t = 0 to T = 1 t0 at one dt, side by side for the two
systems (benchmark group per dt), and attaches to the record:

* the global errors of q, q-dot (and xi_T) at T for that dt (reference: solve_ivp DOP853,
  rtol = atol = 1e-13);
* the fitted local and global orders of the system (slope and standard error) and the orders
  derived in Chapter 2;
* the cost per step [ns].

Run: ``pytest tests/benchmarks/test_verlet_orders.py --benchmark-only -p no:randomly``.
Numba is warmed up outside the timed region.  Accuracy is reported, not asserted (the
assertions live in validation/test_ch2_verlet.py).
"""
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.studies import verlet_accuracy as va

SYSTEMS = ("hertz_normal", "hertz_dashpot")
DTS = (1e-2, 1e-3, 1e-4)
T_FINAL = 1.0


@pytest.fixture(scope="module")
def systems():
    return va.standard_systems(include_variants=False)


@pytest.fixture(scope="module")
def measured(systems):
    """Orders of each benchmarked system (quick-scale grids), computed once per module."""
    g = va.scale_grids("quick")
    return {name: va.measure(systems[name], local_dts=g["local_dts"], t_final=T_FINAL,
                             nsteps=g["nsteps"]) for name in SYSTEMS}


@pytest.fixture(scope="module")
def references(systems):
    return {name: systems[name].reference(T_FINAL) for name in SYSTEMS}


def _nan_to_none(x):
    return None if (isinstance(x, float) and math.isnan(x)) else x


@pytest.mark.parametrize("dt", DTS, ids=lambda d: f"dt={d:g}")
@pytest.mark.parametrize("name", SYSTEMS)
def test_verlet_orders(benchmark, systems, measured, references, name, dt):
    system = systems[name]
    nsteps = int(round(T_FINAL / dt))
    s0 = system.initial()
    tr.velocity_verlet(system.packing(s0), system.model, dt, 2)    # compile outside timing

    holder = {}

    def setup():
        holder["p"] = system.packing(s0)
        return (holder["p"], system.model, dt, nsteps), {}

    benchmark.group = f"velocity Verlet to T={T_FINAL:g}, dt={dt:g}"
    benchmark.pedantic(tr.velocity_verlet, setup=setup, rounds=7, iterations=1,
                       warmup_rounds=1)
    p = holder["p"]
    xi = p.contacts.xi[0].copy() if system.has_history else np.zeros(0)
    eq, ev, ex = va.state_errors(va.State(p.q, p.v, xi), references[name])
    m = measured[name]
    orders = {f"{kind}_{var}_{conv}": [round(f.slope, 4), round(f.stderr, 4)]
              for (kind, var, conv), f in m.fits.items()}
    benchmark.extra_info.update(
        system=name, velocity_dependent=m.velocity_dependent, dt=dt, nsteps=nsteps,
        t_final=T_FINAL, ns_per_step=benchmark.stats.stats.median / nsteps * 1e9,
        global_error_q=eq, global_error_qdot=ev, global_error_xi=_nan_to_none(ex),
        fitted_orders=orders,
        derived_orders={k: _nan_to_none(v) for k, v in m.expected.items()},
        fit_window_dt_max=m.dt_fit_max, qdot_ratio_scheme_fresh=m.qdot_ratio)
