"""``ch3.run`` on an executor: with ``THESIS_REPRO_WORKERS`` > 1 (what
``thesis-repro reproduce --workers N`` sets) or ``THESIS_REPRO_SCHEDULER`` (``--scheduler``) the
missing grid points are computed one seed per worker and written to the store by the client.

The physics is the same arithmetic in another process, so the records must be bit-for-bit equal
to the serial ones; a second call must load everything (no unit computed)."""
import numpy as np
import pytest

from thesis_repro.studies import ch3_spectra as ch3
from thesis_repro.store.records import Store
from thesis_repro.store.sweep import executor_args

# tiny grid: N = 16 Hertz disks, one phi, two k_T (frictionless and 1e-4), two seeds;
# coarse compression (Phi = 1e-2) as in the quick scale
GRID = dict(n=16, phis=(0.9,), kts=(0.0, 1e-4), seeds=(0, 1))
OPTS = dict(simulate=False)


def _run(monkeypatch, root, **env):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(root))
    for k in ("THESIS_REPRO_WORKERS", "THESIS_REPRO_SCHEDULER"):
        monkeypatch.delenv(k, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return ch3.run(GRID["n"], GRID["phis"], GRID["kts"], GRID["seeds"], **OPTS)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    try:
        yield _run(mp, tmp_path_factory.mktemp("serial"))
    finally:
        mp.undo()


def _assert_identical(a: dict, b: dict):
    assert a.keys() == b.keys()
    for g in a:
        assert a[g].keys() == b[g].keys(), g
        for k in a[g]:
            assert np.array_equal(np.asarray(a[g][k]), np.asarray(b[g][k]), equal_nan=True), (g, k)


def test_parallel_equals_serial_and_resumes(serial, tmp_path, monkeypatch):
    assert executor_args() == dict(workers=1, scheduler=None)     # serial by default
    par = _run(monkeypatch, tmp_path, THESIS_REPRO_WORKERS="2")
    assert executor_args() == dict(workers=2, scheduler=None)
    _assert_identical(serial, par)
    # records were written by the client: packings (2 seeds x 1 phi) and 2 x 2 samples
    st = Store(tmp_path)
    assert len(st.keys(ch3.PACKING_UNIT)) == 2 and len(st.keys(ch3.SAMPLE_UNIT)) == 4
    # a second call (serial) loads all four samples from the parallel run's records
    again = _run(monkeypatch, tmp_path)
    _assert_identical(serial, again)


def test_parallel_uses_stored_packings(serial, tmp_path, monkeypatch):
    """Packings already in the store travel to the workers (not prepared again); only the new
    k_T is analysed, and its frictionless-packing input is the stored one."""
    _run(monkeypatch, tmp_path)                   # serial: fills packings + samples
    st = Store(tmp_path)
    before = {k: st.paths(ch3.PACKING_UNIT, k)[0].stat().st_mtime_ns
              for k in st.keys(ch3.PACKING_UNIT)}
    monkeypatch.setenv("THESIS_REPRO_WORKERS", "2")
    more = ch3.run(GRID["n"], GRID["phis"], (1e-2,), GRID["seeds"], **OPTS)
    assert set(more) == {(0.9, 1e-2, s) for s in GRID["seeds"]}
    after = {k: st.paths(ch3.PACKING_UNIT, k)[0].stat().st_mtime_ns
             for k in st.keys(ch3.PACKING_UNIT)}
    assert after == before                        # no packing rewritten
    assert len(st.keys(ch3.SAMPLE_UNIT)) == 6
