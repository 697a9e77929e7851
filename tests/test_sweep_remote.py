"""A sweep on a real ``dask.distributed`` deployment: a scheduler and a worker
started as separate operating-system processes with the ``dask`` command line, exactly as a user
starts them on a cluster, and the sweep pointed at them by address and by scheduler file.

Unlike the ``LocalCluster`` test in ``test_sweep.py`` (scheduler and worker inside the test
process), here the unit function is pickled by reference, shipped over TCP and executed in a
process that imported ``thesis_repro`` itself; results come back to the client, which writes
the store (so workers need no shared filesystem).
"""
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from thesis_repro.store.records import Store
from thesis_repro.store.sweep import demo_unit, grid, make_executor, run_sweep

distributed = pytest.importorskip("dask.distributed", reason="needs the [dask] extra")

POINTS = grid(seed=range(3), n=[4, 7])
START_TIMEOUT_S = 90   # scheduler + worker start-up on a loaded 2-core machine: ~5-20 s


def _dask_cli():
    exe = shutil.which("dask", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "dask"]


@pytest.fixture(scope="module")
def deployment(tmp_path_factory):
    """``dask scheduler`` + one ``dask worker`` process; yields (address, scheduler_file)."""
    d = tmp_path_factory.mktemp("dask")
    sfile = d / "scheduler.json"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", DASK_DISTRIBUTED__WORKER__DAEMON="False")
    log_s = open(d / "scheduler.log", "w")
    log_w = open(d / "worker.log", "w")
    sched = subprocess.Popen(_dask_cli() + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                            "--no-dashboard", "--scheduler-file", str(sfile)],
                             stdout=log_s, stderr=subprocess.STDOUT, env=env, cwd=d)
    procs = [sched]
    try:
        t0 = time.monotonic()
        while not sfile.exists():
            if sched.poll() is not None or time.monotonic() - t0 > START_TIMEOUT_S:
                pytest.fail(f"dask scheduler did not start: {(d / 'scheduler.log').read_text()}")
            time.sleep(0.2)
        worker = subprocess.Popen(_dask_cli() + ["worker", "--scheduler-file", str(sfile),
                                                 "--nworkers", "1", "--nthreads", "1",
                                                 "--no-dashboard", "--local-directory", str(d)],
                                  stdout=log_w, stderr=subprocess.STDOUT, env=env, cwd=d)
        procs.append(worker)
        with distributed.Client(scheduler_file=str(sfile), timeout=START_TIMEOUT_S) as c:
            c.wait_for_workers(1, timeout=START_TIMEOUT_S)
            address = c.scheduler.address
        yield address, str(sfile)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        log_s.close()
        log_w.close()


@pytest.fixture(scope="module")
def inline_result(tmp_path_factory):
    return run_sweep(demo_unit, POINTS, name="demo", store=Store(tmp_path_factory.mktemp("in")),
                     workers=1, progress=False)


@pytest.mark.parametrize("how", ["address", "scheduler-file"])
def test_remote_scheduler_equals_inline(deployment, inline_result, tmp_path, how):
    address, sfile = deployment
    fac = make_executor(scheduler=address if how == "address" else sfile)
    try:
        res = run_sweep(demo_unit, POINTS, name="demo", store=Store(tmp_path), executor=fac,
                        progress=False)
    finally:
        fac.close()
    assert res.ok and res.computed == len(POINTS) and res.executor.startswith("dask(")
    # same seed and arithmetic on the worker process: bit-for-bit identical results, same keys
    for a, b in zip(res.records, inline_result.records):
        assert a.key == b.key
        assert np.array_equal(a["eigenvalues"], b["eigenvalues"])
    # the worker ran in another process: its provenance is the client's store write, and the
    # unit's wall time was measured on the worker (positive)
    assert all(r.wall_time_s is not None and r.wall_time_s >= 0 for r in res.records)


def test_remote_failure_reported_others_kept(deployment, tmp_path):
    address, _ = deployment
    pts = POINTS[:2] + [{"seed": 5, "n": 3, "fail": True}]
    fac = make_executor(scheduler=address)
    try:
        res = run_sweep(demo_unit, pts, name="demo", store=Store(tmp_path), executor=fac,
                        progress=False)
    finally:
        fac.close()
    assert res.computed == 2 and len(res.failures) == 1
    assert res.failures[0].error == "ValueError" and "asked to fail" in res.failures[0].message
