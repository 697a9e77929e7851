"""Cost of the entry guards (thesis_repro.kernel.guards) on the calls that pay them most often.

Pairs side by side: ``what=guarded`` is the package as shipped; ``what=unguarded`` switches the
guards off (``integrate._GUARDS = False``, which skips the scalar and shape checks fused into
``evaluate_forces``, and the guard functions monkeypatched to no-ops), so the ratio of a pair is
the guards' share of the call.  The finiteness of q, v and xi in ``evaluate_forces`` comes with
its skin test and its test of the force, which run in both (docs/reliability.md compares against
the call without them).  Calls: a bare ``evaluate_forces`` at N = 128, 1024, 4096 (Hooke
FB packings), one FIRE relaxation (N = 128, after a strain step of 1e-4, to F_Th = 1e-14) and one
AQS step (N = 128: strain 1e-4, FIRE+Newton to 1e-14, theory g, lambda_min).

``interleaved_ratio`` in ``extra_info`` (on the guarded row) is the median over rounds that
alternate guarded and unguarded batches in one process (CPU time), which a loaded machine's
drift does not bias.  ``python tests/benchmarks/test_guard_cost.py`` prints the whole table from
one interleaved run (docs/reliability.md lists it).
"""
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

import thesis_repro as tr
from thesis_repro.studies import ch4_aqs as runs
from thesis_repro.analysis import contacts, modes, rigidity
from thesis_repro.kernel import guards, integrate
from thesis_repro.kernel.integrate import evaluate_forces, fire
from thesis_repro.protocols.relax import relax_to_fb

sys.path.insert(0, os.path.dirname(__file__))
from conftest import jammed_packing  # noqa: E402

HOOKE = tr.thesis_harmonic(1.0)
_id = lambda x, *a, **k: x                      # noqa: E731
_none = lambda *a, **k: None                    # noqa: E731
PATCHES = [(integrate, "_GUARDS", False),
           (integrate, "check_packing", _id),
           (integrate, "check_real", lambda name, x, *a, **k: float(x)),
           (integrate, "check_finite", lambda name, x, *a, **k: x),
           (contacts, "check_packing", _id),
           (contacts, "check_no_coincident", _none),
           (rigidity, "check_packing", _id),
           (rigidity, "check_finite", lambda name, x, *a, **k: x),
           (rigidity, "check_matrix", lambda name, x, *a, **k: x),
           (modes, "check_matrix", lambda name, x, *a, **k: x),
           (modes, "check_finite", lambda name, x, *a, **k: x),
           (guards, "check_matrix", lambda name, x, *a, **k: x),
           (guards, "check_packing", _id)]          # relaxers, aqs, matrices import it at call time


def _set(on, originals):
    for (mod, name, off), orig in zip(PATCHES, originals):
        setattr(mod, name, orig if on else off)


def interleaved(fn, reps, rounds):
    """(median guarded [s], median unguarded [s], median ratio, interquartile ratio) over
    ``rounds`` rounds of ``reps`` calls each, guarded and unguarded alternating in order."""
    originals = [getattr(m, n) for m, n, _ in PATCHES]
    t = {True: [], False: []}
    ratios = []
    try:
        for r in range(rounds):
            dt = {}
            for on in ((True, False) if r % 2 == 0 else (False, True)):
                _set(on, originals)
                t0 = time.process_time()
                for _ in range(reps):
                    fn()
                dt[on] = (time.process_time() - t0) / reps
                t[on].append(dt[on])
            ratios.append(dt[True] / dt[False])
    finally:
        _set(True, originals)
    qs = statistics.quantiles(ratios, n=4)
    return statistics.median(t[True]), statistics.median(t[False]), statistics.median(ratios), \
        (qs[0], qs[2])


def _forces_call(n):
    p = jammed_packing(n, normal="hooke")
    p.ensure_contacts()
    return lambda: evaluate_forces(p, HOOKE)


_start = {}


def _aqs_start():
    if "p" not in _start:
        _start["p"] = runs.start_packing("harmonic", 128, 1)
    return _start["p"]


def _fire_call():
    p = _aqs_start()

    def call():
        q = p.copy()
        tr.step_strain(q, 1e-4)
        st = fire(q, HOOKE, tr.F_TH)
        assert st.converged
    return call


def _aqs_call():
    p = _aqs_start()

    def call():
        q = p.copy()
        tr.step_strain(q, 1e-4)
        st = relax_to_fb(q, HOOKE, tr.F_TH, method="fire+newton")
        assert st.converged
        rigidity.rigidity(q, HOOKE, matrix="hessian", stress="sym")
        rigidity.lambda_min(q, HOOKE)
    return call


CASES = {"forces128": (lambda: _forces_call(128), 400, 30),
         "forces1024": (lambda: _forces_call(1024), 200, 30),
         "forces4096": (lambda: _forces_call(4096), 50, 30),
         "fire128": (_fire_call, 2, 20),
         "aqs128": (_aqs_call, 2, 20)}


@pytest.mark.parametrize("what", ["guarded", "unguarded"])
@pytest.mark.parametrize("case", list(CASES))
def test_bench_guard_cost(benchmark, case, what, monkeypatch):
    make, reps, rounds = CASES[case]
    call = make()
    call()                                          # compile outside the timing
    info = {}
    if what == "guarded":
        tg, tu, ratio, iqr = interleaved(call, reps, max(rounds // 3, 4))
        info = dict(interleaved_ratio=ratio, interleaved_iqr=iqr,
                    guarded_us=tg * 1e6, unguarded_us=tu * 1e6)
    else:
        for mod, name, off in PATCHES:
            monkeypatch.setattr(mod, name, off)
    benchmark.extra_info.update(case=case, **info)
    benchmark(call)


if __name__ == "__main__":
    print(f"load average {os.getloadavg()}")
    rows = []
    for case, (make, reps, rounds) in CASES.items():
        call = make()
        call()
        tg, tu, ratio, iqr = interleaved(call, reps, rounds)
        print(f"| {case} | {tg * 1e6:.1f} | {tu * 1e6:.1f} | {ratio:.4f} | "
              f"{iqr[0]:.4f}-{iqr[1]:.4f} | {rounds} x {reps} |", flush=True)
    print(f"load average {os.getloadavg()}")
