"""Chapter computations through the result store: thesis_repro.store.cached,
ch3.prepare_packings / ch3.run and ch4_runs.coarse_run / branch_run.

A unit computed once is loaded the second time (the computation is counted and must not run
again), and with THESIS_REPRO_NO_COMPUTE=1 a missing record raises NotComputedError naming the
unit instead of computing.  The heavy kernels are replaced by counting stand-ins (monkeypatch):
what is tested here is the store plumbing; the physics of the real units is validated in
validation/test_ch3_*.py and validation/test_ch4_aqs.py, which run through the same code.
"""
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.protocols import aqs
from thesis_repro.studies import ch3_spectra as ch3, ch4_aqs as ch4_runs
from thesis_repro.kernel.atomic import save_arrays
from thesis_repro.store.cached import cached, decode, encode
from thesis_repro.store.records import NotComputedError, Store


@pytest.fixture
def results(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(tmp_path))
    monkeypatch.delenv("THESIS_REPRO_NO_COMPUTE", raising=False)
    return tmp_path


def _value():
    from thesis_repro.studies.verlet_accuracy import OrderFit
    import dataclasses
    fit_fields = {f.name: 1.0 for f in dataclasses.fields(OrderFit)}
    return {"arr": np.arange(6.0).reshape(2, 3), "ints": np.arange(3, dtype=np.int64),
            ("local", "q", "fresh"): (1.5, math.nan, np.float64(2.0)), 1e-4: [None, True, "x"],
            "inf": -math.inf, "model": tr.thesis_hertz(1e-4), "fit": OrderFit(**fit_fields),
            "packing": tr.new_packing(8, 0.8, seed=3), "cplx": np.array([1 + 2j, 3.0])}


def _same(a, b):
    """Structural equality with NaN == NaN and arrays compared bit for bit."""
    if isinstance(a, tr.Packing):
        return (isinstance(b, tr.Packing) and np.array_equal(a.q, b.q) and a.L == b.L
                and np.array_equal(a.diam, b.diam) and a.gamma == b.gamma)
    if isinstance(a, np.ndarray) or isinstance(a, np.generic):
        return np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b)
    if isinstance(a, float):
        return isinstance(b, float) and (a == b or (math.isnan(a) and math.isnan(b)))
    if isinstance(a, dict):
        return (type(b) is dict and list(a) == list(b)          # same keys in the same order
                and all(_same(a[k], b[k]) for k in a))
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return a == b


def test_encode_decode_round_trip():
    v = _value()
    arrays, tree = encode(v)
    assert _same(v, decode(tree, arrays))


def test_dict_order_survives_the_store(results):
    """The sidecar is written with sorted keys; dict order (e.g. table rows) must not change."""
    v = {"zeta": 1, "alpha": 2, "mid": {"b": 1, "a": 2}}
    cached("unit_order", {}, lambda: v)
    back = cached("unit_order", {}, lambda: pytest.fail("recomputed"))
    assert list(back) == ["zeta", "alpha", "mid"] and list(back["mid"]) == ["b", "a"]


def test_encode_rejects_what_it_cannot_restore():
    with pytest.raises(ValueError, match="cannot store"):
        encode({"f": lambda x: x})
    with pytest.raises(ValueError, match="cannot store"):
        encode(object())


def test_cached_computes_once_then_loads(results):
    calls = []

    def heavy(x, scale=1.0):
        calls.append(x)
        return {"x": np.full(3, x * scale), "v": _value()}

    a = cached("unit_test", {"x": 2, "scale": 3.0}, heavy, 2, scale=3.0)
    b = cached("unit_test", {"x": 2, "scale": 3.0}, heavy, 2, scale=3.0)
    assert calls == [2]                                # second call loaded from the store
    assert _same(a, b) and np.array_equal(b["x"], [6.0, 6.0, 6.0])
    c = cached("unit_test", {"x": 3, "scale": 3.0}, heavy, 3, scale=3.0)   # other params
    assert calls == [2, 3] and np.array_equal(c["x"], [9.0] * 3)
    st = Store(results)
    assert len(st.keys("unit_test")) == 2


def test_cached_no_compute_raises_for_missing_record(results, monkeypatch):
    cached("unit_test", {"x": 1}, lambda: 1.0)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    assert cached("unit_test", {"x": 1}, lambda: 1 / 0) == 1.0      # stored: loaded
    with pytest.raises(NotComputedError, match="unit_test"):
        cached("unit_test", {"x": 2}, lambda: pytest.fail("computed with NO_COMPUTE set"))


# --- Chapter 3 -----------------------------------------------------------------------------

@pytest.fixture
def fake_ch3(monkeypatch):
    """Counting stand-ins for the compression path and the analysis."""
    counts = {"prepare": 0, "analyse": 0}

    def prepare(n, phis, model, seed, **kw):
        counts["prepare"] += 1
        return {phi: tr.new_packing(n, phi, seed=seed) for phi in phis}

    def analyse(p0, kt, **opts):
        counts["analyse"] += 1
        return {"kt": np.float64(kt), "phi": np.float64(p0.phi), "q0": p0.q[:, 0].copy(),
                "residual": np.float64(1e-15)}

    monkeypatch.setattr(ch3, "prepare", prepare)
    monkeypatch.setattr(ch3, "analyse", analyse)
    monkeypatch.setattr(ch3, "residual", lambda p, m: 0.0)     # stand-ins are not FB states
    return counts


def test_ch3_units_computed_once(results, fake_ch3):
    args = dict(increment=1e-2, tol_intermediate=1e-10, spectra=True, rigidity=False)
    a = ch3.run(8, (0.86, 0.90), (0.0, 1e-4), (1, 2), **args)
    assert fake_ch3 == {"prepare": 2, "analyse": 8}          # 2 seeds; 2 phi x 2 kt x 2 seeds
    st = Store(results)
    assert len(st.keys(ch3.PACKING_UNIT)) == 4 and len(st.keys(ch3.SAMPLE_UNIT)) == 8
    b = ch3.run(8, (0.86, 0.90), (0.0, 1e-4), (1, 2), **args)
    assert fake_ch3 == {"prepare": 2, "analyse": 8}          # all loaded
    assert a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    # a new k_T needs its analyses only; the packings are loaded (one record per seed x phi)
    ch3.run(8, (0.86, 0.90), (1e-2,), (1, 2), **args)
    assert fake_ch3 == {"prepare": 2, "analyse": 12}
    packs = ch3.prepare_packings(8, (0.86, 0.90), (1, 2), increment=1e-2)
    assert fake_ch3["prepare"] == 2
    assert np.array_equal(packs[(1, 0.86)].q[:, 0], a[(0.86, 0.0, 1)]["q0"])
    rec = st.load(ch3.PACKING_UNIT, ch3.packing_params(8, (0.86, 0.90), 1, 1e-2, 1e-10, 0.86))
    assert rec is not None and rec.status["converged"] is True and rec.meta["seed"] == 1


def test_ch3_no_compute_raises(results, fake_ch3, monkeypatch):
    ch3.run(8, (0.86,), (0.0,), (1,))
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    ch3.run(8, (0.86,), (0.0,), (1,))                        # stored: loads
    with pytest.raises(NotComputedError, match=r"ch3_sample N=8 phi=0.86 kt=0.0001 seed=1"):
        ch3.run(8, (0.86,), (1e-4,), (1,))
    with pytest.raises(NotComputedError, match=r"ch3_packing N=8 seed=2"):
        ch3.prepare_packings(8, (0.86,), (2,))
    assert fake_ch3 == {"prepare": 1, "analyse": 1}


# --- Chapter 4 -----------------------------------------------------------------------------

@pytest.fixture
def fake_aqs(monkeypatch):
    """A counting stand-in for run_aqs that writes its checkpoint like the real one."""
    calls = []

    def run_aqs(packing, model, config, *, checkpoint=None, **kw):
        calls.append(checkpoint)
        p = packing.copy()
        n = 4
        rec = {k: np.linspace(0.0, config.gamma_max, n) + i for i, k in
               enumerate(aqs.RECORD_FIELDS)}
        rec["gamma"] = np.linspace(p.gamma, p.gamma + config.gamma_max, n)
        ev = {f"minus_{k}": v for k, v in aqs.pack_state(p).items()}
        ev.update({f"plus_{k}": v for k, v in aqs.pack_state(p).items()})
        ev["scalars"] = np.array([rec["gamma"][1], rec["gamma"][2], 1, 0, 1, 0, 1, 0.0])
        ev["created"] = np.array([3], np.int64)
        ev["broken"] = np.array([], np.int64)
        if checkpoint is not None:                      # as the real driver: a file exists
            save_arrays(checkpoint, {"x": np.zeros(1)})
        return aqs.AQSResult(rec, [ev], p, config, True, n - 1)

    monkeypatch.setattr(aqs, "run_aqs", run_aqs)
    monkeypatch.setattr(ch4_runs, "prepare",
                        lambda n, phis, m, seed, **kw: {0.9: tr.new_packing(n, 0.9, seed=seed)})
    import thesis_repro.protocols.prepare as protocols
    monkeypatch.setattr(protocols, "residual", lambda p, m: 0.0)
    return calls


def test_ch4_runs_computed_once_and_resumable_checkpoint_in_store(results, fake_aqs):
    r1 = ch4_runs.coarse_run("harmonic", 8, 1, 0.003)
    assert len(fake_aqs) == 1
    ck = fake_aqs[0]
    assert ck.startswith(str(results / "_checkpoints" / ch4_runs.RUN_UNIT))   # inside the store
    import os
    assert not os.path.exists(ck)                      # removed once the record is written
    r2 = ch4_runs.coarse_run("harmonic", 8, 1, 0.003)
    assert len(fake_aqs) == 1                          # loaded
    assert r2.finished and r2.trials == r1.trials and r2.config == r1.config
    assert all(np.array_equal(r1.records[k], r2.records[k]) for k in r1.records)
    # (NaN in the packed neighbor-list scalars stands for "no reference box": equal_nan)
    assert len(r2.events) == 1 and all(np.array_equal(r1.events[0][k], r2.events[0][k],
                                                      equal_nan=True) for k in r1.events[0])
    assert np.array_equal(r1.packing.q, r2.packing.q)
    rec, evs, r = ch4_runs.branch_run("harmonic", 8, 1, 0.003, 1e-5, r2)
    rec2, evs2, _ = ch4_runs.branch_run("harmonic", 8, 1, 0.003, 1e-5, r2)
    assert len(fake_aqs) == 2 and all(np.array_equal(rec[k], rec2[k]) for k in rec)
    st = Store(results)
    assert [len(st.keys(u)) for u in (ch4_runs.START_UNIT, ch4_runs.RUN_UNIT,
                                      ch4_runs.BRANCH_UNIT)] == [1, 1, 1]
    meta = next(st.records(ch4_runs.RUN_UNIT)).meta
    assert meta["status"]["finished"] is True and meta["params"]["config"]["gamma_max"] == 0.003


def test_ch4_runs_no_compute_raises(results, fake_aqs, monkeypatch):
    ch4_runs.coarse_run("harmonic", 8, 1, 0.003)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    ch4_runs.coarse_run("harmonic", 8, 1, 0.003)
    with pytest.raises(NotComputedError, match=r"ch4_aqs .*\"gamma_max\": 0.004"):
        ch4_runs.coarse_run("harmonic", 8, 1, 0.004)
    with pytest.raises(NotComputedError, match="ch4_start kind=harmonic_noproj"):
        ch4_runs.start_packing("harmonic_noproj", 8, 1)
    assert len(fake_aqs) == 1
