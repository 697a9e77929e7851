"""Parameter sweeps: a grid of units mapped over any ``concurrent.futures``-style executor.

A sweep is a unit function ``fn(params) -> UnitResult | dict of arrays | (arrays, scalars[,
status])`` (a module-level function, so that it pickles), a unit ``name`` and a list of parameter
points (:func:`grid` builds the cartesian product, e.g. samples x phi x k_T/k_N).  Each point is a
unit of the :class:`~thesis_repro.store.Store`: points already stored (valid checksum) are not
submitted, the others run on the executor and are saved *by the calling process* as each one
completes, so an interrupted sweep resumes where it stopped and the workers need no access to
the results folder (a remote Dask cluster works with a local store).

Executors (:func:`make_executor`):

* default: a local ``ProcessPoolExecutor`` with ``workers`` processes (``THESIS_REPRO_WORKERS``
  or ``os.cpu_count()``); ``workers=1`` runs in the calling process (no pickling, no pool);
* ``scheduler="tcp://host:8786"`` (or a scheduler JSON file, or ``"local"`` for a
  ``dask.distributed.LocalCluster`` of ``workers`` processes): a ``dask.distributed.Client``'s
  ``concurrent.futures`` executor (``pip install thesis_repro[dask]``); ``THESIS_REPRO_SCHEDULER``
  sets the default;
* any object with ``submit(fn, *args) -> Future`` (``concurrent.futures.Executor``).

Failures: an exception in one unit is reported in :attr:`SweepResult.failures` (parameters,
exception type, message, traceback) and does not stop the others; their results are stored.  If
a worker *process* dies (segfault, ``os._exit``, out of memory) the local pool breaks: the units
that were running are set aside, the pool is rebuilt, the rest continue, and the set-aside units
are rerun one at a time so that the culprit is identified and reported alone.

Progress: a tqdm bar with ETA on stderr when it is a terminal and ``CI`` is not set; quiet
otherwise.

Example
-------
>>> from thesis_repro.sweep import grid, run_sweep, demo_unit
>>> points = grid(seed=[0, 1], n=[4, 8])
>>> res = run_sweep(demo_unit, points, name="demo", store=Store("/tmp/results"), workers=2)
>>> res.computed, res.cached, len(res.failures)     # doctest: +SKIP
(4, 0, 0)
"""
from __future__ import annotations

import concurrent.futures as cf
import itertools
import os
import sys
import time
import traceback
import warnings
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np

from .store import (CorruptRecordWarning, Store, UnitResult, as_unit_result, canonical,
                    compute_enabled, unit_key)


# --------------------------------------------------------------------------------------------
# grids
# --------------------------------------------------------------------------------------------
def grid(**axes) -> list[dict]:
    """Cartesian product of parameter axes, in the order given (last axis fastest).

    A scalar is an axis of length 1.  ``grid(seed=range(2), phi=[0.84, 0.9], kt=1e-4)`` ->
    4 dicts.

    Parameters
    ----------
    **axes
        Parameter name -> iterable of values (or a scalar); units those of the parameter.

    Returns
    -------
    list of dict
        One parameter point per combination.

    Raises
    ------
    ValueError
        If an axis is empty.
    """
    names, values = [], []
    for k, v in axes.items():
        if isinstance(v, (str, bytes, dict)) or not hasattr(v, "__iter__"):
            v = [v]
        v = list(v)
        if not v:
            raise ValueError(f"grid axis {k!r} is empty")
        names.append(k)
        values.append(v)
    return [dict(zip(names, combo)) for combo in itertools.product(*values)]


# --------------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------------
class _InlineExecutor(cf.Executor):
    """Runs each unit in the calling process at submit time (workers=1)."""

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - reported per unit
            fut.set_exception(exc)
        return fut


def default_workers() -> int:
    """``THESIS_REPRO_WORKERS`` or ``os.cpu_count()``.

    Returns
    -------
    int
        Number of local worker processes, >= 1.

    Raises
    ------
    ValueError
        If ``THESIS_REPRO_WORKERS`` is not an integer >= 1.
    """
    w = os.environ.get("THESIS_REPRO_WORKERS")
    if w:
        try:
            w = int(w)
        except ValueError:
            raise ValueError(f"THESIS_REPRO_WORKERS must be an integer >= 1, got {w!r}") from None
        if w < 1:
            raise ValueError(f"THESIS_REPRO_WORKERS must be an integer >= 1, got {w}")
        return w
    return os.cpu_count() or 1


class ExecutorFactory:
    """Builds (and rebuilds after a broken pool) the executor of a sweep.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (>= 1); default :func:`default_workers`.
    scheduler : str, optional
        Dask scheduler address (``tcp://host:port``), a scheduler JSON file, or ``"local"``;
        default ``THESIS_REPRO_SCHEDULER`` if set, else a local process pool.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.workers = int(workers) if workers is not None else default_workers()
        self.scheduler = scheduler if scheduler is not None else (
            os.environ.get("THESIS_REPRO_SCHEDULER") or None)
        self._client = None
        self._cluster = None

    @property
    def kind(self) -> str:
        """``"inline"``, ``"process-pool(n)"`` or ``"dask(address)"`` (recorded with the sweep)."""
        if self.scheduler:
            return f"dask({self.scheduler})"
        return "inline" if self.workers == 1 else f"process-pool({self.workers})"

    @property
    def rebuildable(self) -> bool:
        """True for a local process pool, which is rebuilt after a worker dies."""
        return not self.scheduler and self.workers > 1

    def window(self) -> int:
        """How many units to keep in flight.

        Returns
        -------
        int
            The worker count (twice the dask threads for a dask cluster).
        """
        if self._client is not None:
            try:
                n = sum(w.get("nthreads", 1) for w in self._client.scheduler_info()["workers"].values())
                return max(2 * n, 1)
            except Exception:  # noqa: BLE001
                return 2 * self.workers
        return self.workers

    def new(self) -> cf.Executor:
        """A fresh executor: inline for one worker, a process pool, or a dask executor.

        Returns
        -------
        concurrent.futures.Executor
        """
        if self.scheduler:
            return self._dask_executor()
        if self.workers == 1:
            return _InlineExecutor()
        return cf.ProcessPoolExecutor(max_workers=self.workers)

    def _dask_executor(self):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ValueError("scheduler given but dask.distributed is not installed: "
                             "pip install 'thesis_repro[dask]'") from None
        if self._client is None:
            s = self.scheduler
            if s == "local":
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                             processes=True, dashboard_address=None)
                self._client = Client(self._cluster)
            elif s.endswith(".json") and os.path.exists(s):
                self._client = Client(scheduler_file=s)
            else:
                self._client = Client(s)
        return self._client.get_executor()

    def close(self):
        """Close the dask client and local cluster, if any."""
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(workers: int | None = None, scheduler: str | None = None) -> ExecutorFactory:
    """An :class:`ExecutorFactory` (use as ``run_sweep(..., executor=make_executor(2))``).

    Parameters
    ----------
    workers : int, optional
        Local worker processes (>= 1); default :func:`default_workers`.
    scheduler : str, optional
        Dask scheduler address, scheduler JSON file or ``"local"`` (see :class:`ExecutorFactory`).

    Returns
    -------
    ExecutorFactory
    """
    return ExecutorFactory(workers, scheduler)


# --------------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------------
@dataclass
class UnitFailure:
    """A unit that raised or whose worker died.

    Attributes
    ----------
    params : dict
        The unit's parameters.
    key : str
        Its record key.
    error : str
        Exception type name.
    message : str
        Exception message.
    traceback : str
        Formatted traceback ("" when the worker died).
    """

    params: dict
    key: str
    error: str          # exception type
    message: str
    traceback: str = ""

    def __str__(self):
        return f"{self.key} {self.params}: {self.error}: {self.message}"


@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    records : list of Record or None
        One per input point, in input order (None where the unit failed).
    computed, cached : int
        Units computed in this call / served from the store.
    failures : list of UnitFailure
        The units that raised or whose worker died.
    wall_time_s : float
        Wall time of the sweep [s].
    executor : str
        :attr:`ExecutorFactory.kind` of the executor used.
    """

    records: list
    computed: int = 0
    cached: int = 0
    failures: list = field(default_factory=list)
    wall_time_s: float = 0.0
    executor: str = ""

    @property
    def ok(self) -> bool:
        """True when no unit failed."""
        return not self.failures

    def raise_on_failure(self):
        """Raise RuntimeError listing the failed units (one line each).

        Returns
        -------
        SweepResult
            ``self`` when nothing failed.
        """
        if self.failures:
            lines = "\n".join(str(f) for f in self.failures)
            raise RuntimeError(f"{len(self.failures)} of {len(self.records)} units failed:\n{lines}")
        return self


def _timed_call(fn, params):
    """Run in the worker: (UnitResult, wall time)."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = as_unit_result(fn(params))
    return res, (time.perf_counter() - t0, time.process_time() - c0)


def progress_enabled(progress=None) -> bool:
    """Progress bar on? ``None`` = auto: stderr is a terminal and ``CI`` is not set.

    Parameters
    ----------
    progress : bool, optional
        Forced on or off; None decides automatically.

    Returns
    -------
    bool
    """
    if progress is not None:
        return bool(progress)
    return sys.stderr.isatty() and not os.environ.get("CI")


def run_sweep(fn, points, *, name: str, store: Store | None = None, executor=None,
              workers: int | None = None, scheduler: str | None = None, progress=None,
              desc: str | None = None) -> SweepResult:
    """Compute every point of a sweep not yet in the store, on an executor.

    Parameters
    ----------
    fn : callable
        Module-level unit function ``fn(params)``; returns a :class:`UnitResult`, a dict of
        arrays or ``(arrays, scalars[, status])``.
    points : sequence of dict
        Parameter points (:func:`grid`); include the seed.  Duplicates are computed once.
    name : str
        Unit name (store folder).
    store : Store, optional
        Default ``Store()`` (``THESIS_REPRO_RESULTS`` or ./results).
    executor : ExecutorFactory or concurrent.futures.Executor, optional
        Default ``make_executor(workers, scheduler)``.  A plain executor is used as given (not
        shut down, not rebuilt after a worker death).
    workers, scheduler : optional
        See :class:`ExecutorFactory` (ignored if ``executor`` is given).
    progress : bool, optional
        Force the progress bar on/off; default auto (:func:`progress_enabled`).
    desc : str, optional
        Label of the progress bar (default ``name``).

    Returns
    -------
    SweepResult
    """
    t_start = time.perf_counter()
    store = store if store is not None else Store()
    points = [dict(p) for p in points]
    keys = [unit_key(name, p) for p in points]
    records = {}
    cached = 0
    todo = {}
    corrupt = {}
    for k, p in zip(keys, points):
        if k in records or k in todo:
            continue
        rec, reason = store.lookup(name, p)
        if rec is not None:
            records[k] = rec
            cached += 1
        else:
            todo[k] = p
            if reason != "missing":
                corrupt[k] = reason
    if corrupt and compute_enabled():
        warnings.warn(f"{len(corrupt)} corrupt store records of {name!r} are recomputed: "
                      + "; ".join(f"{name}/{k}: {r}" for k, r in corrupt.items()),
                      CorruptRecordWarning, stacklevel=2)
    failures = {}
    computed = 0
    if todo:
        from .store import NotComputedError
        if not compute_enabled():
            bad = "".join(f"; corrupt, not used: {name}/{k} ({r})" for k, r in corrupt.items())
            raise NotComputedError(f"{len(todo)} units of {name!r} are not in the store "
                                   f"{store.root} (THESIS_REPRO_NO_COMPUTE is set){bad}")
    own = executor is None or isinstance(executor, ExecutorFactory)
    factory = executor if isinstance(executor, ExecutorFactory) else (
        make_executor(workers, scheduler) if executor is None else None)
    bar = None
    if todo and progress_enabled(progress):
        from tqdm.auto import tqdm
        bar = tqdm(total=len(todo), desc=desc or name, unit="unit", file=sys.stderr)

    def finish(k, fut):
        nonlocal computed
        try:
            res, (wall, cpu) = fut.result()
        except BrokenProcessPool:
            raise
        except BaseException as exc:  # noqa: BLE001 - reported per unit
            failures[k] = UnitFailure(canonical(todo[k]), k, type(exc).__name__, str(exc),
                                      "".join(traceback.format_exception(exc)))
        else:
            try:
                records[k] = store.save(name, todo[k], res.arrays, scalars=res.scalars,
                                        status=res.status, wall_time_s=wall,
                                        cpu_time_s=cpu)
                computed += 1
            except Exception as exc:  # noqa: BLE001 - e.g. non-storable output
                failures[k] = UnitFailure(canonical(todo[k]), k, type(exc).__name__,
                                          f"result could not be stored: {exc}",
                                          "".join(traceback.format_exception(exc)))
        if bar is not None:
            bar.update(1)

    def run_queue(queue, ex, window):
        """Run the queue of keys on ``ex``; returns ``(broken, rest)``: the keys in flight when a
        worker process died and the keys not yet submitted (both empty when all ran)."""
        queue = list(queue)
        inflight = {}
        while queue or inflight:
            while queue and len(inflight) < window:
                k = queue.pop(0)
                try:
                    inflight[ex.submit(_timed_call, fn, todo[k])] = k
                except BrokenProcessPool:
                    queue.insert(0, k)
                    break
            if not inflight:
                return [], queue   # pool broke before anything ran
            done, _ = cf.wait(list(inflight), return_when=cf.FIRST_COMPLETED)
            broken = []
            for fut in done:
                k = inflight.pop(fut)
                try:
                    finish(k, fut)
                except BrokenProcessPool:
                    broken.append(k)
            if broken:
                broken += [inflight.pop(f) for f in list(inflight)]
                return broken, queue
        return [], []

    if todo:
        ex = executor if not own else factory.new()
        window = factory.window() if own else (getattr(executor, "_max_workers", None) or 2)
        try:
            pending = list(todo)
            suspects = []
            while pending:
                broken, rest = run_queue(pending, ex, window)
                if not broken and not rest:
                    break
                # a worker process died: the in-flight units are suspects
                if not (own and factory.rebuildable):
                    for k in broken + rest:
                        failures[k] = UnitFailure(canonical(todo[k]), k, "BrokenProcessPool",
                                                  "a worker process died; unit not completed")
                        if bar is not None:
                            bar.update(1)
                    break
                ex.shutdown(wait=False, cancel_futures=True)
                ex = factory.new()
                suspects += broken
                pending = rest
            # rerun suspects one at a time to find the culprit(s)
            for k in suspects:
                broken, rest = run_queue([k], ex, 1)
                if broken or rest:
                    failures[k] = UnitFailure(canonical(todo[k]), k, "BrokenProcessPool",
                                              "the worker process died while running this unit "
                                              "(segfault, os._exit or out of memory)")
                    if bar is not None:
                        bar.update(1)
                    ex.shutdown(wait=False, cancel_futures=True)
                    ex = factory.new()
        finally:
            if own:
                ex.shutdown(wait=True)
                if executor is None:
                    factory.close()
            if bar is not None:
                bar.close()
    return SweepResult(records=[records.get(k) for k in keys], computed=computed, cached=cached,
                       failures=list(failures.values()),
                       wall_time_s=time.perf_counter() - t_start,
                       executor=(factory.kind if factory is not None else type(executor).__name__))


# --------------------------------------------------------------------------------------------
# demo unit (used by the tests and examples; cheap and deterministic)
# --------------------------------------------------------------------------------------------
def demo_unit(params: dict) -> UnitResult:
    """Deterministic toy unit: eigenvalues of a random symmetric n x n matrix from ``seed``.

    Parameters
    ----------
    params : dict
        ``seed`` (int), ``n`` (int >= 1); optional ``fail`` (raise ValueError), ``die``
        (terminate the worker process with ``os._exit(3)``), ``sleep`` [s].

    Returns
    -------
    UnitResult
        ``arrays["eigenvalues"]`` (ascending), ``scalars["trace"]`` and a converged status.
    """
    if params.get("sleep"):
        time.sleep(float(params["sleep"]))
    if params.get("fail"):
        raise ValueError(f"demo unit asked to fail (seed={params.get('seed')})")
    if params.get("die"):
        os._exit(3)
    n = int(params["n"])
    rng = np.random.default_rng(int(params["seed"]))
    a = rng.standard_normal((n, n))
    w = np.linalg.eigvalsh(a + a.T)
    return UnitResult(arrays={"eigenvalues": w}, scalars={"trace": float(np.sum(w))},
                      status={"converged": True})


__all__ = ["grid", "run_sweep", "make_executor", "ExecutorFactory", "SweepResult",
           "UnitFailure", "default_workers", "progress_enabled", "demo_unit"]
