"""``ch4_runs.coarse_runs``: Chapter 4's samples on the sweep executor (one sample per worker,
records written by the client) give records bit-for-bit equal to the serial runs.

The physics is the same arithmetic in another process; every array of every record (AQS
records, events, final packing) and the start packing must be identical, and a second call must
load everything (nothing computed)."""
import numpy as np
import pytest

from thesis_repro.studies import ch4_aqs as runs
from thesis_repro.store.records import Store

# tiny and short: N = 16 harmonic disks, two samples, 30 strain steps of 1e-4
KIND, N, SEEDS, GMAX = "harmonic", 16, (1, 2), 0.003


def _env(monkeypatch, root):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(root))
    for k in ("THESIS_REPRO_WORKERS", "THESIS_REPRO_SCHEDULER", "THESIS_REPRO_NO_COMPUTE"):
        monkeypatch.delenv(k, raising=False)


def _same_result(a, b):
    assert a.records.keys() == b.records.keys()
    for f in a.records:
        assert np.array_equal(a.records[f], b.records[f], equal_nan=True), f
    assert len(a.events) == len(b.events)
    for ea, eb in zip(a.events, b.events):
        assert ea.keys() == eb.keys()
        for k in ea:
            assert np.array_equal(np.asarray(ea[k]), np.asarray(eb[k]), equal_nan=True), k
    assert np.array_equal(a.packing.q, b.packing.q)
    assert a.finished == b.finished and a.trials == b.trials


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    root = tmp_path_factory.mktemp("serial")
    try:
        _env(mp, root)
        yield root, runs.coarse_runs(KIND, N, SEEDS, GMAX)
    finally:
        mp.undo()


def test_pool_equals_serial_and_resumes(serial, tmp_path, monkeypatch):
    root_s, ser = serial
    _env(monkeypatch, tmp_path)
    par = runs.coarse_runs(KIND, N, SEEDS, GMAX, workers=2)
    assert sorted(par) == list(SEEDS)
    for s in SEEDS:
        _same_result(ser[s], par[s])
    # the client wrote the same records: start packings and runs, same keys, same arrays
    a, b = Store(root_s), Store(tmp_path)
    for unit in (runs.START_UNIT, runs.RUN_UNIT):
        assert sorted(a.keys(unit)) == sorted(b.keys(unit)) and len(a.keys(unit)) == len(SEEDS)
    for s in SEEDS:
        pa, _ = runs.run_params(KIND, N, s, GMAX)
        ra, rb = a.load(runs.RUN_UNIT, pa), b.load(runs.RUN_UNIT, pa)
        assert ra.arrays.keys() == rb.arrays.keys()
        for k in ra.arrays:
            assert np.array_equal(ra.arrays[k], rb.arrays[k], equal_nan=True), k
        assert rb.meta["cpu_time_s"] > 0 and ra.meta["cpu_time_s"] > 0
    # no checkpoint left behind; a second call loads both samples
    assert not list((tmp_path / "_checkpoints").rglob("*.npz"))
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    again = runs.coarse_runs(KIND, N, SEEDS, GMAX, workers=2)
    for s in SEEDS:
        _same_result(ser[s], again[s])


def test_pool_uses_stored_start(serial, tmp_path, monkeypatch):
    """A start packing already in the store travels to the worker (not prepared again)."""
    _, ser = serial
    _env(monkeypatch, tmp_path)
    runs.start_packing(KIND, N, SEEDS[0])
    st = Store(tmp_path)
    assert len(st.keys(runs.START_UNIT)) == 1
    par = runs.coarse_runs(KIND, N, SEEDS[:1], GMAX, workers=2)
    _same_result(ser[SEEDS[0]], par[SEEDS[0]])


def test_missing_sample_without_compute_names_the_seeds(tmp_path, monkeypatch):
    _env(monkeypatch, tmp_path)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    from thesis_repro.store.records import NotComputedError
    with pytest.raises(NotComputedError, match=r"seed=1 .*seed=2 "):
        runs.coarse_runs(KIND, N, SEEDS, GMAX)


def test_dask_cluster_equals_serial(serial, tmp_path, monkeypatch):
    """The same on a Dask cluster (``scheduler="local"``: a LocalCluster of 2 worker processes;
    no shared checkpoint, the client writes the records)."""
    pytest.importorskip("dask.distributed")
    _, ser = serial
    _env(monkeypatch, tmp_path)
    par = runs.coarse_runs(KIND, N, SEEDS, GMAX, scheduler="local", workers=2)
    for s in SEEDS:
        _same_result(ser[s], par[s])
    assert len(Store(tmp_path).keys(runs.RUN_UNIT)) == len(SEEDS)
