"""Parameter sweeps: a grid of units mapped over any ``concurrent.futures``-style executor.

A sweep is a unit function ``fn(params) -> UnitResult | dict of arrays | (arrays, scalars[,
status])`` (a module-level function, so that it pickles), a unit ``name`` and a list of parameter
points (:func:`grid` builds the cartesian product, e.g. samples x phi x k_T/k_N).  Each point is a
unit of the :class:`~thesis_repro.store.records.Store`: points already stored (valid checksum) are not
submitted, the others run on the executor and are saved *by the calling process* as each one
completes, so an interrupted sweep resumes where it stopped and the workers need no access to
the results folder (a remote Dask cluster works with a local store).

Executors (:func:`make_executor`):

* default: a local ``ProcessPoolExecutor`` with ``workers`` processes (default
  :func:`default_workers`); ``workers=1`` runs in the calling process (no pickling, no pool);
* ``scheduler="tcp://host:8786"`` (or a scheduler JSON file, or ``"local"`` for a
  ``dask.distributed.LocalCluster`` of ``workers`` processes): a ``dask.distributed.Client``'s
  ``concurrent.futures`` executor (``pip install thesis_repro[dask]``); the default is
  :func:`thesis_repro.store.settings.scheduler` (``THESIS_REPRO_SCHEDULER``);
* any object with ``submit(fn, *args) -> Future`` (``concurrent.futures.Executor``).

Units that share work are computed together with ``batch=``: points with the same batch key go
to one call ``fn([params, ...])`` that returns one result per point (one compression path
gives the packings at every phi of a sample); each result is still its own record.  Inputs that
are not parameters (a stored start packing) travel with ``inputs=``: ``fn(params, inputs(params))``,
evaluated by the calling process when the unit is submitted (not part of the key).

Failures: an exception in one unit is reported in :attr:`SweepResult.failures` (parameters,
exception type, message, traceback) and does not stop the others; their results are stored.  If
a worker *process* dies (segfault, ``os._exit``, out of memory) the local pool breaks: the units
that were running are set aside, the pool is rebuilt, the rest continue, and the set-aside units
are rerun one at a time so that the culprit is identified and reported alone.

Progress: a tqdm bar with ETA on stderr when it is a terminal and ``CI`` is not set; quiet
otherwise.

Example
-------
>>> from thesis_repro.store.sweep import grid, run_sweep, demo_unit
>>> points = grid(seed=[0, 1], n=[4, 8])
>>> res = run_sweep(demo_unit, points, name="demo", store=Store("/tmp/results"), workers=2)
>>> res.computed, res.cached, len(res.failures)     # doctest: +SKIP
(4, 0, 0)
"""
from __future__ import annotations

import concurrent.futures as cf
import itertools
import json
import os
import sys
import time
import traceback
import warnings
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np

from thesis_repro.store import settings
from thesis_repro.store.records import (
    CorruptRecordWarning, NotComputedError, Store, UnitResult, as_unit_result, canonical,
    unit_key)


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
    """Number of workers of a parallel sweep.

    Returns
    -------
    int
        :func:`thesis_repro.store.settings.workers` (``THESIS_REPRO_WORKERS``) or
        ``os.cpu_count()`` (at least 1).
    """
    return settings.workers() or os.cpu_count() or 1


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
        self.scheduler = scheduler if scheduler is not None else settings.scheduler()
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


def executor_args(workers: int | None = None, scheduler: str | None = None) -> dict:
    """``workers`` / ``scheduler`` for a study's sweep.

    The sweep runs serially in the calling process (``workers=1``: notebooks, tests) unless
    ``workers`` > 1 or a ``scheduler`` is given, or, when neither is given,
    :mod:`thesis_repro.store.settings` asks for one (``thesis-repro --workers N`` /
    ``--scheduler``).

    Parameters
    ----------
    workers : int, optional
        Number of worker processes.
    scheduler : str, optional
        Dask scheduler address, scheduler file or ``local``.

    Returns
    -------
    dict
        ``workers`` and ``scheduler`` for :func:`run_sweep`; ``scheduler`` None means a local
        pool (or inline).
    """
    if workers is None and scheduler is None:
        workers, scheduler = settings.workers(), settings.scheduler()
    if scheduler is None and (workers is None or workers <= 1):
        return dict(workers=1, scheduler=None)
    return dict(workers=workers, scheduler=scheduler)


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


_NO_INPUT = object()


def _timed_call(fn, params, extra=_NO_INPUT, batched=False):
    """Run in the worker: (list of UnitResult, (wall, CPU) time [s] of the whole call)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(params) if extra is _NO_INPUT else fn(params, extra)
    if batched:
        out = list(out)
        if len(out) != len(params):
            raise ValueError(f"a batched unit must return one result per point: got "
                             f"{len(out)} for {len(params)}")
        res = [as_unit_result(r) for r in out]
    else:
        res = [as_unit_result(out)]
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
    return sys.stderr.isatty() and not settings.in_ci()


def run_sweep(fn, points, *, name: str, store: Store | None = None, executor=None,
              workers: int | None = None, scheduler: str | None = None, progress=None,
              desc: str | None = None, batch=None, inputs=None, label=None) -> SweepResult:
    """Compute every point of a sweep not yet in the store, on an executor.

    Parameters
    ----------
    fn : callable
        Module-level unit function ``fn(params)``; returns a :class:`UnitResult`, a dict of
        arrays or ``(arrays, scalars[, status])``.  With ``batch``: ``fn([params, ...])``
        returning a list of such results, one per point; with ``inputs`` the input (or the
        list of inputs of the batch) is a second argument.
    points : sequence of dict
        Parameter points (:func:`grid`); include the seed.  Duplicates are computed once.
    name : str
        Unit name (store folder).
    store : Store, optional
        Default ``Store()`` (``THESIS_REPRO_RESULTS`` or ./results).  Whether missing units may
        be computed is :meth:`Store.computing`.
    executor : ExecutorFactory or concurrent.futures.Executor, optional
        Default ``make_executor(workers, scheduler)``.  A plain executor is used as given (not
        shut down, not rebuilt after a worker death).
    workers, scheduler : optional
        See :class:`ExecutorFactory` (ignored if ``executor`` is given).
    progress : bool, optional
        Force the progress bar on/off; default auto (:func:`progress_enabled`).
    desc : str, optional
        Label of the progress bar (default ``name``).
    batch : callable, optional
        ``batch(params) -> hashable``: the missing points with one key are computed in one
        call of ``fn`` (module docstring); the recorded wall / CPU times are the call's,
        shared equally among its points.
    inputs : callable, optional
        ``inputs(params) -> object``: an input that is not a parameter, evaluated here when
        the unit is submitted and passed to ``fn`` (pickled to the worker).
    label : callable, optional
        ``label(params) -> str`` names a unit in messages; default name and parameters.

    Returns
    -------
    SweepResult

    Raises
    ------
    NotComputedError
        If a point is missing (or corrupt) and the store may not compute.
    """
    t_start = time.perf_counter()
    store = store if store is not None else Store()
    points = [dict(p) for p in points]
    keys = [unit_key(name, p) for p in points]
    label = label or (lambda p: f"{name} {json.dumps(canonical(p), sort_keys=True)}")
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
    if todo and not store.computing():
        bad = "".join(f"; corrupt, not used: {name}/{k} ({r})" for k, r in corrupt.items())
        first = [label(p) for p in list(todo.values())[:4]]
        more = ", ..." if len(todo) > 4 else ""
        raise NotComputedError(f"{len(todo)} of {len(set(keys))} units of {name!r} are not in "
                               f"the store {store.root} (THESIS_REPRO_NO_COMPUTE is set; run "
                               f"`thesis-repro reproduce`): {', '.join(first)}{more}{bad}")
    if corrupt:
        warnings.warn(f"{len(corrupt)} corrupt store records of {name!r} are recomputed: "
                      + "; ".join(f"{name}/{k}: {r}" for k, r in corrupt.items()),
                      CorruptRecordWarning, stacklevel=2)
    # tasks: one per missing point, or one per batch of missing points
    tasks = {}
    for k, p in todo.items():
        tasks.setdefault(batch(p) if batch is not None else k, []).append(k)
    tasks = {i: ks for i, ks in enumerate(tasks.values())}
    failures = {}
    computed = 0
    own = executor is None or isinstance(executor, ExecutorFactory)
    factory = executor if isinstance(executor, ExecutorFactory) else (
        make_executor(workers, scheduler) if executor is None else None)
    bar = None
    if todo and progress_enabled(progress):
        from tqdm.auto import tqdm
        bar = tqdm(total=len(todo), desc=desc or name, unit="unit", file=sys.stderr)

    def fail(t, error, message, tb=""):
        for k in tasks[t]:
            failures[k] = UnitFailure(canonical(todo[k]), k, error, message, tb)
        if bar is not None:
            bar.update(len(tasks[t]))

    def submit(ex, t):
        ps = [todo[k] for k in tasks[t]]
        if batch is None:
            args = (ps[0],) if inputs is None else (ps[0], inputs(ps[0]))
        else:
            args = (ps,) if inputs is None else (ps, [inputs(p) for p in ps])
        return ex.submit(_timed_call, fn, *args, batched=batch is not None)

    def finish(t, fut):
        nonlocal computed
        try:
            res, (wall, cpu) = fut.result()
        except BrokenProcessPool:
            raise
        except BaseException as exc:  # noqa: BLE001 - reported per unit
            fail(t, type(exc).__name__, str(exc), "".join(traceback.format_exception(exc)))
            return
        share = len(tasks[t])
        for k, r in zip(tasks[t], res):
            try:
                records[k] = store.save(name, todo[k], r.arrays, scalars=r.scalars,
                                        status=r.status, wall_time_s=wall / share,
                                        cpu_time_s=cpu / share)
                computed += 1
                store.computed += 1
            except Exception as exc:  # noqa: BLE001 - e.g. non-storable output
                failures[k] = UnitFailure(canonical(todo[k]), k, type(exc).__name__,
                                          f"result could not be stored: {exc}",
                                          "".join(traceback.format_exception(exc)))
            if bar is not None:
                bar.update(1)

    def run_queue(queue, ex, window):
        """Run the queue of tasks on ``ex``; returns ``(broken, rest)``: the tasks in flight
        when a worker process died and the tasks not yet submitted (both empty when all ran)."""
        queue = list(queue)
        inflight = {}
        while queue or inflight:
            while queue and len(inflight) < window:
                t = queue.pop(0)
                try:
                    inflight[submit(ex, t)] = t
                except BrokenProcessPool:
                    queue.insert(0, t)
                    break
            if not inflight:
                return [], queue   # pool broke before anything ran
            done, _ = cf.wait(list(inflight), return_when=cf.FIRST_COMPLETED)
            broken = []
            for fut in done:
                t = inflight.pop(fut)
                try:
                    finish(t, fut)
                except BrokenProcessPool:
                    broken.append(t)
            if broken:
                broken += [inflight.pop(f) for f in list(inflight)]
                return broken, queue
        return [], []

    if tasks:
        ex = executor if not own else factory.new()
        window = factory.window() if own else (getattr(executor, "_max_workers", None) or 2)
        try:
            pending = list(tasks)
            suspects = []
            while pending:
                broken, rest = run_queue(pending, ex, window)
                if not broken and not rest:
                    break
                # a worker process died: the in-flight tasks are suspects
                if not (own and factory.rebuildable):
                    for t in broken + rest:
                        fail(t, "BrokenProcessPool", "a worker process died; unit not completed")
                    break
                ex.shutdown(wait=False, cancel_futures=True)
                ex = factory.new()
                suspects += broken
                pending = rest
            # rerun suspects one at a time to find the culprit(s)
            for t in suspects:
                broken, rest = run_queue([t], ex, 1)
                if broken or rest:
                    fail(t, "BrokenProcessPool", "the worker process died while running this "
                         "unit (segfault, os._exit or out of memory)")
                    ex.shutdown(wait=False, cancel_futures=True)
                    ex = factory.new()
        finally:
            if own:
                ex.shutdown(wait=True)
                if executor is None:
                    factory.close()
            if bar is not None:
                bar.close()
    store.loaded += cached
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


__all__ = ["grid", "run_sweep", "executor_args", "make_executor", "ExecutorFactory", "SweepResult",
           "UnitFailure", "default_workers", "progress_enabled", "demo_unit"]
