"""Sweeps: grids, local pool vs dask.distributed LocalCluster, per-unit
failures (exceptions and dead workers) that do not lose the other units, progress policy."""
import concurrent.futures as cf

import numpy as np
import pytest

from thesis_repro.store.records import Store
from thesis_repro.store.sweep import (
    ExecutorFactory, demo_unit, grid, make_executor, progress_enabled, run_sweep)

POINTS = grid(seed=range(4), n=[3, 6])


def test_grid_product_order():
    g = grid(seed=range(2), phi=[0.84, 0.9], kt=1e-4)
    assert g == [{"seed": 0, "phi": 0.84, "kt": 1e-4}, {"seed": 0, "phi": 0.9, "kt": 1e-4},
                 {"seed": 1, "phi": 0.84, "kt": 1e-4}, {"seed": 1, "phi": 0.9, "kt": 1e-4}]
    with pytest.raises(ValueError, match="empty"):
        grid(seed=[])


def _values(res):
    return [r["eigenvalues"] for r in res.records]


@pytest.fixture(scope="module")
def local_pool_result(tmp_path_factory):
    st = Store(tmp_path_factory.mktemp("pool"))
    res = run_sweep(demo_unit, POINTS, name="demo", store=st, workers=2, progress=False)
    assert res.ok and res.computed == len(POINTS) and res.executor == "process-pool(2)"
    return res


def test_inline_equals_pool(local_pool_result, tmp_path):
    res = run_sweep(demo_unit, POINTS, name="demo", store=Store(tmp_path), workers=1,
                    progress=False)
    # same seed, same arithmetic: bit-for-bit identical
    assert all(np.array_equal(a, b) for a, b in zip(_values(res), _values(local_pool_result)))


def test_dask_local_cluster_equals_pool(local_pool_result, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="needs the [dask] extra")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        # through the scheduler address, as `thesis-repro --scheduler ADDRESS` does
        fac = make_executor(scheduler=cluster.scheduler_address)
        try:
            res = run_sweep(demo_unit, POINTS, name="demo", store=Store(tmp_path), executor=fac,
                            progress=False)
        finally:
            fac.close()
    assert res.ok and res.computed == len(POINTS) and res.executor.startswith("dask(")
    assert all(np.array_equal(a, b) for a, b in zip(_values(res), _values(local_pool_result)))
    assert [r.key for r in res.records] == [r.key for r in local_pool_result.records]


def test_plain_executor_accepted(local_pool_result, tmp_path):
    with cf.ThreadPoolExecutor(2) as ex:
        res = run_sweep(demo_unit, POINTS, name="demo", store=Store(tmp_path), executor=ex,
                        progress=False)
    assert all(np.array_equal(a, b) for a, b in zip(_values(res), _values(local_pool_result)))


@pytest.mark.parametrize("workers", [1, 2])
def test_failing_unit_reported_others_kept(tmp_path, workers):
    pts = POINTS + [{"seed": 9, "n": 3, "fail": True}]
    st = Store(tmp_path)
    res = run_sweep(demo_unit, pts, name="demo", store=st, workers=workers, progress=False)
    assert res.computed == len(POINTS) and len(res.failures) == 1
    f = res.failures[0]
    assert f.error == "ValueError" and "asked to fail" in f.message and f.params["seed"] == 9
    assert "Traceback" in f.traceback and res.records[-1] is None
    with pytest.raises(RuntimeError, match="1 of 9 units failed"):
        res.raise_on_failure()
    again = run_sweep(demo_unit, pts, name="demo", store=st, workers=workers, progress=False)
    assert again.cached == len(POINTS) and again.computed == 0 and len(again.failures) == 1


def test_dead_worker_identified_alone(tmp_path):
    """os._exit in one unit breaks the process pool; the culprit is found by rerunning the units
    that were in flight one at a time, every other unit is stored."""
    pts = POINTS[:3] + [{"seed": 7, "n": 3, "die": True}] + POINTS[3:]
    res = run_sweep(demo_unit, pts, name="demo", store=Store(tmp_path), workers=2, progress=False)
    assert [f.params.get("die") for f in res.failures] == [True]
    assert res.failures[0].error == "BrokenProcessPool"
    assert res.computed == len(POINTS) and sum(r is not None for r in res.records) == len(POINTS)


def test_progress_policy(monkeypatch):
    monkeypatch.setenv("CI", "1")
    assert progress_enabled(None) is False          # quiet in CI
    assert progress_enabled(True) is True
    monkeypatch.delenv("CI")
    import sys
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert progress_enabled(None) is False          # quiet when not a terminal


def test_bad_workers():
    with pytest.raises(ValueError, match="workers"):
        ExecutorFactory(workers=0)
    with pytest.raises(ValueError, match="workers"):
        ExecutorFactory(workers=1.5)


def test_workers_env(monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_WORKERS", "3")
    assert ExecutorFactory().workers == 3
    monkeypatch.setenv("THESIS_REPRO_WORKERS", "zero")
    with pytest.raises(ValueError, match="THESIS_REPRO_WORKERS"):
        ExecutorFactory()
