"""Cost of the entry guards (thesis_repro.guards) on the calls that pay them most often.

``what=guarded`` is the package as shipped; ``what=unguarded`` swaps the guard functions for
no-ops (monkeypatched), so the ratio is the guards' share of the call.  ``interleaved_ratio`` in
``extra_info`` is the median over rounds that alternate guarded and unguarded batches in one
process (CPU time), which a loaded machine's drift does not bias; docs/reliability.md lists the
measured numbers, also against the package before the guards, in alternating processes.
"""
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

import thesis_repro as tr
from thesis_repro import contacts, guards, integrate
from thesis_repro.integrate import evaluate_forces

from conftest import jammed_packing

MODEL = tr.thesis_harmonic(1.0)
PATCHES = [(integrate, "check_packing", lambda p, *a, **k: p),
           (integrate, "check_real", lambda name, x, *a, **k: float(x)),
           (contacts, "check_packing", lambda p, *a, **k: p),
           (contacts, "check_no_coincident", lambda *a, **k: None),
           (guards, "check_packing", lambda p, *a, **k: p)]


def _set(on, originals):
    for (mod, name, noop), orig in zip(PATCHES, originals):
        setattr(mod, name, orig if on else noop)


def _interleaved_ratio(fn, reps=200, rounds=20):
    originals = [getattr(m, n) for m, n, _ in PATCHES]
    ratios = []
    try:
        for r in range(rounds):
            t = {}
            for on in ((True, False) if r % 2 == 0 else (False, True)):
                _set(on, originals)
                t0 = time.process_time()
                for _ in range(reps):
                    fn()
                t[on] = time.process_time() - t0
            ratios.append(t[True] / t[False])
    finally:
        _set(True, originals)
    return statistics.median(ratios)


@pytest.mark.parametrize("what", ["guarded", "unguarded"])
def test_bench_guard_forces(benchmark, what, monkeypatch):
    p = jammed_packing(1024, normal="hooke")
    p.ensure_contacts()
    call = lambda: evaluate_forces(p, MODEL)      # noqa: E731
    ratio = _interleaved_ratio(call) if what == "guarded" else None
    if what == "unguarded":
        for mod, name, noop in PATCHES:
            monkeypatch.setattr(mod, name, noop)
    benchmark.extra_info.update(N=1024, interleaved_ratio=ratio)
    benchmark(call)
