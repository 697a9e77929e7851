"""Result store: round trip, schema readable without the package,
canonical keys, atomic writes under SIGKILL, corrupt records detected and recomputed, resume."""
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings

import numpy as np
import pytest

from thesis_repro.store.records import (
    SCHEMA, CorruptRecordWarning, NotComputedError, Store, UnitResult, canonical, packing_arrays,
    packing_from_arrays, unit_key)
from thesis_repro.store.sweep import grid, run_sweep


def _arrays():
    rng = np.random.default_rng(0)
    return {"x": rng.standard_normal((5, 3)), "i": np.arange(7, dtype=np.int64),
            "u": np.array([1, 0, 1], dtype=np.uint8), "s": np.float64(2.5)}


def test_round_trip_and_sidecar(tmp_path):
    st = Store(tmp_path)
    params = {"seed": 3, "phi": 0.9, "kt": 1e-4, "mu": math.inf, "ns": (1, 2)}
    a = _arrays()
    rec = st.save("unitA", params, a, scalars={"G": 0.123}, status={"converged": True,
                                                                  "residual": 1e-15},
                  wall_time_s=1.5)
    back = st.load("unitA", dict(reversed(list(params.items()))))   # order does not matter
    assert back is not None and back.key == rec.key
    for k, v in a.items():
        # bit-for-bit: npz stores the raw bytes
        assert back[k].dtype == np.asarray(v).dtype and np.array_equal(back[k], v)
    meta = back.meta
    assert meta["schema"] == SCHEMA and meta["seed"] == 3 and meta["wall_time_s"] == 1.5
    assert meta["params"]["mu"] == "inf" and meta["params"]["ns"] == [1, 2]
    assert back.scalars == {"G": 0.123} and back.status["converged"] is True
    for v in ("thesis_repro", "python", "numpy", "scipy", "numba"):
        assert meta["versions"][v]
    assert "git_commit" in meta and "created" in meta and "host" in meta
    # readable without the package, as documented: plain json + np.load(allow_pickle=False)
    npz, js = st.paths("unitA", rec.key)
    raw = json.loads(js.read_text())
    with np.load(npz, allow_pickle=False) as z:
        assert set(z.files) == set(raw["arrays"]) and np.array_equal(z["x"], a["x"])


def test_keys_are_canonical():
    base = {"seed": 1, "phi": 0.9, "kt": [1e-4, 1.0]}
    k = unit_key("u", base)
    assert k == unit_key("u", {"kt": (1e-4, np.float64(1.0)), "phi": np.float64(0.9),
                               "seed": np.int64(1)})
    assert k != unit_key("u", {**base, "seed": 2}) and k != unit_key("v", base)
    assert len(k) == 24 and int(k, 16) >= 0
    from thesis_repro import ContactModel
    m = canonical({"model": ContactModel("hooke", kt=1.0)})
    assert m["model"]["__type__"] == "ContactModel" and m["model"]["mu"] == "inf"


@pytest.mark.parametrize("bad", [{"a": np.zeros(3)}, {"a": {1, 2}}, {1: 2}, {"a": object()}])
def test_non_canonical_params_rejected(bad):
    with pytest.raises(ValueError, match="canonical|keys"):
        unit_key("u", bad)


@pytest.mark.parametrize("name", ["", ".hidden", "_validation", "a/b", "a b", None])
def test_bad_unit_name(tmp_path, name):
    with pytest.raises(ValueError, match="unit name"):
        Store(tmp_path).save(name, {"seed": 1}, {})


def test_object_arrays_rejected(tmp_path):
    with pytest.raises(ValueError, match="object dtype"):
        Store(tmp_path).save("u", {"seed": 1}, {"a": np.array([None, 1], dtype=object)})


def _counting_unit(params):
    path = params["log"]
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.write(fd, f"{params['seed']}\n".encode())
    os.close(fd)
    if params.get("sleep"):
        time.sleep(params["sleep"])
    return {"value": np.full(3, float(params["seed"]))}


@pytest.mark.parametrize("how", ["npz_bytes", "json_truncated", "json_schema", "params_tampered",
                                 "npz_missing", "array_shape"])
def test_corrupt_record_detected_and_recomputed(tmp_path, how):
    st = Store(tmp_path)
    log = tmp_path / "log.txt"
    params = {"seed": 4, "log": str(log)}
    rec = st.get_or_compute("unit", params, _counting_unit)
    npz, js = st.paths("unit", rec.key)
    if how == "npz_bytes":
        b = bytearray(npz.read_bytes())
        b[len(b) // 2] ^= 0xFF
        npz.write_bytes(bytes(b))
    elif how == "json_truncated":
        js.write_text(js.read_text()[:40])
    elif how == "json_schema":
        m = json.loads(js.read_text())
        m["schema"] = "something/0"
        js.write_text(json.dumps(m))
    elif how == "params_tampered":
        m = json.loads(js.read_text())
        m["params"]["seed"] = 5
        js.write_text(json.dumps(m))
    elif how == "npz_missing":
        npz.unlink()
    elif how == "array_shape":
        # a consistent npz (checksum updated) whose array disagrees with the sidecar's schema
        import hashlib, io
        buf = io.BytesIO()
        np.savez(buf, value=np.zeros(4))
        npz.write_bytes(buf.getvalue())
        m = json.loads(js.read_text())
        m["npz_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()
        js.write_text(json.dumps(m))
    assert not st.verify("unit", rec.key)[0]
    with pytest.warns(CorruptRecordWarning):
        assert st.load("unit", params) is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CorruptRecordWarning)
        again = st.get_or_compute("unit", params, _counting_unit)
    assert log.read_text().split() == ["4", "4"]          # computed twice: never trusted
    assert np.array_equal(again["value"], [4.0, 4.0, 4.0]) and st.verify("unit", rec.key)[0]


def test_no_compute_mode(tmp_path, monkeypatch):
    st = Store(tmp_path)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    with pytest.raises(NotComputedError, match="not in the store"):
        st.get_or_compute("unit", {"seed": 1, "log": str(tmp_path / "l")}, _counting_unit)
    monkeypatch.delenv("THESIS_REPRO_NO_COMPUTE")
    st.get_or_compute("unit", {"seed": 1, "log": str(tmp_path / "l")}, _counting_unit)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    assert st.get_or_compute("unit", {"seed": 1, "log": str(tmp_path / "l")}, _counting_unit)


# ------------------------------------------------------------------------------------------
# atomicity: a writer killed mid-write leaves no readable partial record
# ------------------------------------------------------------------------------------------
_WRITER = textwrap.dedent("""
    import os, sys, time
    import numpy as np
    from thesis_repro.store import records as S
    root, stop_at, value = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    calls = [0]
    real_fsync = os.fsync
    def fsync(fd):
        # the data is in the temporary file; announce it and wait to be killed
        real_fsync(fd)
        calls[0] += 1
        if calls[0] == stop_at:
            print("WRITING", flush=True)
            time.sleep(60)
    os.fsync = fsync     # thesis_repro.kernel.atomic calls os.fsync
    st = S.Store(root)
    st.save("big", {"seed": 0}, {"a": np.full(200_000, value)}, scalars={"value": value})
    print("DONE", flush=True)
""")


def _run_writer(root, stop_at, value):
    """Start a writer that pauses inside its stop_at-th fsync (1: npz temp file written, 2: the
    sidecar's temp file written after the npz was moved in place) and SIGKILL it there."""
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(root), str(stop_at), str(value)],
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline().strip()
    if line == "WRITING":
        proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    proc.stdout.close()
    return line


@pytest.mark.parametrize("stop_at", [1, 2])
def test_killed_first_write_leaves_no_record(tmp_path, stop_at):
    assert _run_writer(tmp_path, stop_at, 1.0) == "WRITING"
    st = Store(tmp_path)
    assert st.load("big", {"seed": 0}) is None           # missing, not partial
    assert list((tmp_path / "big").glob(".tmp-*"))        # the kill did land mid-write
    assert st.clean() >= 1 and not list((tmp_path / "big").glob(".tmp-*"))


def test_killed_overwrite_never_mixes_old_and_new(tmp_path):
    assert _run_writer(tmp_path, 99, 1.0) == "DONE"      # complete record, value 1
    st = Store(tmp_path)
    assert st.load("big", {"seed": 0}).scalars["value"] == 1.0
    # overwrite with value 2, killed after the new npz is in place but before the sidecar:
    assert _run_writer(tmp_path, 2, 2.0) == "WRITING"
    with pytest.warns(CorruptRecordWarning, match="checksum"):
        assert st.load("big", {"seed": 0}) is None        # old sidecar + new arrays: rejected
    # overwrite killed in the npz temp file: the old record is intact
    assert _run_writer(tmp_path, 99, 3.0) == "DONE"
    assert _run_writer(tmp_path, 1, 4.0) == "WRITING"
    rec = st.load("big", {"seed": 0})
    assert rec.scalars["value"] == 3.0 and np.all(rec["a"] == 3.0)


def test_random_kills_never_leave_inconsistent_record(tmp_path):
    """Kill an unpatched writer loop at arbitrary moments: whatever survives is either absent or
    a record whose arrays match its sidecar (value == a[:])."""
    code = textwrap.dedent("""
        import sys, numpy as np
        from thesis_repro.store.records import Store
        st = Store(sys.argv[1])
        print("GO", flush=True)
        for i in range(1, 10**6):
            st.save("loop", {"seed": 0}, {"a": np.full(300_000, float(i))}, scalars={"i": i})
    """)
    st = Store(tmp_path)
    rng = np.random.default_rng(1)
    for trial in range(4):
        proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "GO"
        time.sleep(0.2 + 0.3 * rng.random())
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CorruptRecordWarning)
            rec = st.load("loop", {"seed": 0})
        if rec is not None:       # absence (killed in the first write) is also correct
            assert np.all(rec["a"] == float(rec.scalars["i"]))


# ------------------------------------------------------------------------------------------
# resume
# ------------------------------------------------------------------------------------------
def test_resume_recomputes_nothing(tmp_path):
    st = Store(tmp_path / "res")
    log = tmp_path / "calls.txt"
    points = grid(seed=range(6), log=str(log))
    r1 = run_sweep(_counting_unit, points, name="cnt", store=st, workers=2, progress=False)
    assert (r1.computed, r1.cached, r1.failures) == (6, 0, [])
    r2 = run_sweep(_counting_unit, points, name="cnt", store=st, workers=2, progress=False)
    assert (r2.computed, r2.cached) == (0, 6)
    assert sorted(log.read_text().split()) == [str(i) for i in range(6)]   # 6 calls in all
    assert [float(r["value"][0]) for r in r2.records] == [float(i) for i in range(6)]


def test_interrupted_sweep_resumes_where_it_stopped(tmp_path):
    """A sweep killed part-way keeps its finished units; the rerun computes only the rest."""
    root, log = tmp_path / "res", tmp_path / "calls.txt"
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(os.path.dirname(__file__))!r})
        from test_store import _counting_unit
        from thesis_repro.store.records import Store
        from thesis_repro.store.sweep import grid, run_sweep
        run_sweep(_counting_unit, grid(seed=range(8), log={str(log)!r}, sleep=0.3), name="cnt",
                  store=Store({str(root)!r}), workers=1, progress=False)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code])
    st = Store(root)
    t0 = time.monotonic()
    # count committed records (verified), not files: a kill between a record's npz and its
    # sidecar leaves a key that is not (yet) a record
    while (sum(st.verify("cnt", k)[0] for k in st.keys("cnt")) < 3
           and time.monotonic() - t0 < 60):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    stored = sum(st.verify("cnt", k)[0] for k in st.keys("cnt"))
    assert 3 <= stored < 8
    calls_before = len(log.read_text().split())
    r = run_sweep(_counting_unit, grid(seed=range(8), log=str(log), sleep=0.3), name="cnt",
                  store=st, workers=2, progress=False)
    assert r.cached == stored and r.computed == 8 - stored and not r.failures
    assert len(log.read_text().split()) == calls_before + 8 - stored


# ------------------------------------------------------------------------------------------
# packings
# ------------------------------------------------------------------------------------------
def test_packing_round_trip_restores_forces(tmp_path):
    import thesis_repro as tr
    model = tr.ContactModel("hooke", kt=1.0)
    p = tr.new_packing(16, 0.88, seed=2)
    tr.evaluate_forces(p, model, update=True)
    dq = np.zeros_like(p.q)
    dq[:, :2] = 1e-3 * np.random.default_rng(0).standard_normal((16, 2))
    p.q += dq
    tr.evaluate_forces(p, model, update=True, dq=dq)   # builds some tangential history
    assert np.any(p.contacts.xi != 0)
    st = Store(tmp_path)
    st.save("pack", {"seed": 2}, packing_arrays(p))
    q = packing_from_arrays(st.load("pack", {"seed": 2}).arrays)
    f1, o1 = tr.evaluate_forces(p, model)
    f2, o2 = tr.evaluate_forces(q, model)
    # same state, same kernel: identical to round-off of a different pair order (none expected)
    assert np.array_equal(f1, f2) and o1["sigma_xy"] == o2["sigma_xy"]


def _as_schema_1(st, name, params):
    """Rewrite a record's sidecar as schema /1 wrote it (before the sidecar values were
    hashed): schema "thesis_repro.store/1", no meta_sha256."""
    js = st.paths(name, unit_key(name, params))[1]
    meta = json.loads(js.read_text())
    meta.pop("meta_sha256")
    meta["schema"] = "thesis_repro.store/1"
    js.write_text(json.dumps(meta, indent=1, sort_keys=True))
    return js


def test_schema_1_record_is_recomputed_not_misread(tmp_path, monkeypatch):
    """A sidecar of another schema is not served: load reports it, get_or_compute recomputes
    it (warning naming the schema), and with computing off it is refused, never used."""
    st = Store(tmp_path)
    params = {"seed": 4}
    st.save("old", params, {"w": np.arange(4.0)}, scalars={"G": 0.25})
    _as_schema_1(st, "old", params)
    assert st.verify("old", unit_key("old", params)) == (
        False, "schema is not 'thesis_repro.store/2' (got 'thesis_repro.store/1')")
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    with pytest.raises(NotComputedError, match="corrupt .*got 'thesis_repro.store/1'"):
        st.get_or_compute("old", params, lambda p: {"w": np.ones(4)})
    monkeypatch.delenv("THESIS_REPRO_NO_COMPUTE")
    with pytest.warns(CorruptRecordWarning, match="store/1"):
        rec = st.get_or_compute("old", params, lambda p: {"w": np.ones(4)})
    assert np.array_equal(rec["w"], np.ones(4)) and rec.meta["schema"] == SCHEMA
    assert st.load("old", params) is not None


# ------------------------------------------------------------------------------------------
# deflated arrays and repack
# ------------------------------------------------------------------------------------------
def _plain_record(st, name, params, arrays):
    """A record as a store writing plain ``np.savez`` left it (same sidecar, raw arrays)."""
    import hashlib
    import io

    from thesis_repro.store.records import meta_digest
    rec = st.save(name, params, arrays, scalars={"G": 0.5}, cpu_time_s=3.0)
    npz, js = st.paths(name, rec.key)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    npz.write_bytes(buf.getvalue())
    meta = json.loads(js.read_text())
    meta["npz_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()
    meta.pop("meta_sha256")
    meta["meta_sha256"] = meta_digest(meta)
    js.write_text(json.dumps(meta))
    return rec.key


def test_records_are_written_deflated(tmp_path):
    import zipfile
    st = Store(tmp_path)
    rec = st.save("unitA", {"seed": 1}, {"x": np.zeros(10_000)})
    npz, _ = st.paths("unitA", rec.key)
    with zipfile.ZipFile(npz) as z:
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist())
    assert npz.stat().st_size < 8 * 10_000 / 10          # zeros deflate > 10x


def test_repack_keeps_arrays_and_provenance(tmp_path):
    st = Store(tmp_path)
    a = {"x": np.random.default_rng(2).standard_normal(20_000), "i": np.arange(5)}
    key = _plain_record(st, "unitA", {"seed": 1}, a)
    old = st.load("unitA", {"seed": 1})
    assert old is not None                                # the plain record is valid as it is
    out = st.repack()
    assert out["records"] == 1 and out["bytes_after"] < out["bytes_before"]
    new = st.load("unitA", {"seed": 1})
    assert new is not None and new.key == key
    for k in a:                                           # bit-for-bit
        assert new[k].dtype == a[k].dtype and new[k].tobytes() == a[k].tobytes()
    for f in ("params", "scalars", "cpu_time_s", "created", "git_commit", "host"):
        assert new.meta[f] == old.meta[f]
    assert st.repack()["records"] == 0                    # nothing left to deflate
    assert not list(tmp_path.rglob("*.orig"))


def test_clean_restores_a_repack_killed_between_its_two_writes(tmp_path):
    import shutil
    st = Store(tmp_path)
    a = {"x": np.arange(1000.0)}
    key = _plain_record(st, "unitA", {"seed": 1}, a)
    npz, js = st.paths("unitA", key)
    orig = npz.with_name(npz.name + ".orig")
    shutil.copy(npz, orig)                                # the repack's copy of the old bytes
    buf = __import__("io").BytesIO()
    np.savez_compressed(buf, **a)
    npz.write_bytes(buf.getvalue())                       # new arrays in place, old sidecar
    with pytest.warns(CorruptRecordWarning, match="checksum"):
        assert st.load("unitA", {"seed": 1}) is None
    assert st.clean() == 1
    rec = st.load("unitA", {"seed": 1})
    assert rec is not None and np.array_equal(rec["x"], a["x"]) and not orig.exists()
