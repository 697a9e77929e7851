"""AQS runs shared by the Chapter 4 / Appendix F–J chapters and validation, in the result store.

Every run is an :func:`thesis_repro.protocols.aqs.run_aqs` call.  A finished run is one record of the
result store (:class:`thesis_repro.store.records.Store`, default root ``THESIS_REPRO_RESULTS`` or
``./results``): unit ``ch4_aqs`` (runs from the start packing) or ``ch4_branch`` (runs branched
at an event), parameters = kind, N, seed, the whole :class:`~thesis_repro.protocols.aqs.AQSConfig` (and
the branch point), arrays ``rec_<field>`` (records), ``ev<e>_<key>`` (events) and ``final_*``
(final packing, :func:`thesis_repro.kernel.packing.packing_arrays`), status ``finished``/``trials``/
``events``.  Start packings are records ``ch4_start``.  Every record is computed through the
store (:meth:`~thesis_repro.store.records.Store.get_or_compute`, or :func:`thesis_repro.store.sweep.run_sweep`
for several samples).  While a run is computed its resumable checkpoint is the file
:meth:`Store.checkpoint_path <thesis_repro.store.records.Store.checkpoint_path>`
(``<root>/_checkpoints/<unit>/<key>.npz``: an interrupted run resumes from it, bit for bit); it
is removed once the record is written.  When the store may not compute
(``THESIS_REPRO_NO_COMPUTE=1``) a missing record raises
:class:`~thesis_repro.store.records.NotComputedError` naming the run.

Branching: every run with the same start and Delta gamma_in is identical up to its first plastic
step at Delta gamma_in (the refinement only starts there).  Runs with a finer Delta gamma_Th are
therefore started from the gamma_c- state of the coarse run's first event (the state before the
plastic coarse step); the prefix of records is the coarse run's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from thesis_repro.protocols import aqs
from thesis_repro.protocols.aqs import Event, config_params  # noqa: F401  (Event: the chapters' view of events)
from thesis_repro.kernel.model import ContactModel, thesis_harmonic
from thesis_repro.kernel.packing import packing_arrays, packing_from_arrays
from thesis_repro.protocols.prepare import F_TH, prepare
from thesis_repro.store.records import Store, UnitResult
from thesis_repro.store.sweep import executor_args, run_sweep

__all__ = ["QuickSpec", "quick_spec", "start_packing", "coarse_run", "coarse_runs",
           "run_params", "start_unit", "run_unit", "branch_run", "model_for", "result_arrays",
           "result_from_record", "PATH_FIELDS", "path_summaries"]

START_UNIT, RUN_UNIT, BRANCH_UNIT = "ch4_start", "ch4_aqs", "ch4_branch"


def _store(store) -> Store:
    return store if store is not None else Store()


@dataclass(frozen=True)
class QuickSpec:
    """Sizes of the Chapter 4 study at one scale (a row of :data:`thesis_repro.studies.scales.CH4`).

    Attributes
    ----------
    n : int
        Number of grains of the single-sample runs.
    seed : int
        The one sample of Figs 4.1-4.8, F.1, G.1-G.3.
    gamma_max : float
        Final strain of the Chapter-4 run [dimensionless].
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    th_list : tuple of float
        Thresholds Delta gamma_Th of the refined runs (App. G) [dimensionless].
    hertz_n : int
        Number of grains of the frictionless Hertz control.
    hertz_seed : int
        Seed of the Hertz control.
    hertz_gamma_max : float
        Final strain of the Hertz control [dimensionless].
    err_gamma_max : float
        Final strain of App. F's run without the projection [dimensionless].
    scale : str
        ``"quick"`` or ``"paper"``.
    seeds : tuple of int
        The samples averaged in Fig. 4.9 (the thesis: 30).
    maps_n : int
        N of Figs 4.4-4.6 (the thesis: 1024).
    fine_th : float
        Delta gamma_Th of the finest branch [dimensionless].
    fine_stall_trials : int or None
        :attr:`~thesis_repro.protocols.aqs.AQSConfig.stall_trials` of the finest branch (None:
        uncapped).
    """

    n: int
    seed: int
    gamma_max: float
    dgamma_in: float
    th_list: tuple
    hertz_n: int
    hertz_seed: int
    hertz_gamma_max: float
    err_gamma_max: float
    scale: str
    seeds: tuple = (1,)
    maps_n: int = 128
    fine_th: float = 1e-8
    fine_stall_trials: int | None = None


def quick_spec(scale: str = "quick") -> QuickSpec:
    """The Chapter 4 study at ``scale`` (:data:`thesis_repro.studies.scales.CH4`).

    quick: N = 128, one sample, gamma to 0.046 (two plastic events of seed 1); paper: N = 128,
    30 samples to gamma = 0.5 with Delta gamma_in = Delta gamma_Th = 1e-4 (Sec. 4.5, Figs 4.1,
    4.9), Delta gamma_Th down to 1e-10 (App. G), maps at N = 1024 (Figs 4.4-4.6).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    QuickSpec
        The sizes of the study.
    """
    from thesis_repro.studies.scales import ch4_params
    c = ch4_params(scale)
    return QuickSpec(c["n"], c["seed"], c["gamma_max"], c["dgamma_in"], tuple(c["th_list"]),
                     c["hertz_n"], c["hertz_seed"], c["hertz_gamma_max"], c["err_gamma_max"],
                     scale, tuple(c["seeds"]), c["maps_n"], c["fine_th"],
                     c.get("fine_stall_trials"))


def model_for(kind: str) -> ContactModel:
    """The contact model of a kind of run.

    Parameters
    ----------
    kind : str
        "harmonic" (projection, the default kernel), "harmonic_noproj" (App. F's model),
        "hertz0" (frictionless Hertz control of App. G).

    Returns
    -------
    ContactModel
        The model (k_T/k_N = 1 for the harmonic kinds).

    Raises
    ------
    ValueError
        If ``kind`` is none of these.
    """
    if kind == "harmonic":
        return thesis_harmonic(1.0)
    if kind == "harmonic_noproj":
        return thesis_harmonic(1.0, projection=False)
    if kind == "hertz0":
        return ContactModel("hertz", kt=0.0)
    raise ValueError(f"kind must be 'harmonic', 'harmonic_noproj' or 'hertz0', got {kind!r}")


def start_params(kind: str, n: int, seed: int) -> dict:
    """Store parameters of the start packing (record ``ch4_start``).

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seed : int
        Seed of the initial configuration.

    Returns
    -------
    dict
        The record's parameters (phi = 0.90, increment 1e-2, intermediate tol 1e-10, FIRE).
    """
    return dict(kind=kind, n=int(n), seed=int(seed), phi=0.90, increment=1e-2,
                tol_intermediate=1e-10, tol=F_TH, relax_method="fire")


def start_unit(params: dict) -> UnitResult:
    """Store unit ``ch4_start``: the FB packing at phi = 0.90 of :func:`start_params`.

    Prepared with increment 1e-2, intermediate tol 1e-10, FIRE.

    Parameters
    ----------
    params : dict
        :func:`start_params`.

    Returns
    -------
    UnitResult
        The packing's arrays, its residual as status.
    """
    from thesis_repro.protocols import prepare as protocols
    kind = params["kind"]
    p = prepare(params["n"], [0.90], model_for(kind), seed=params["seed"], increment=1e-2,
                tol_intermediate=1e-10, relax_method="fire")[0.9]
    res = float(protocols.residual(p, model_for(kind)))
    return UnitResult(packing_arrays(p), status=dict(converged=bool(res < F_TH), residual=res,
                                                     tol=F_TH))


def _start_label(p: dict) -> str:
    return f"{START_UNIT} kind={p['kind']} N={p['n']} seed={p['seed']}"


def start_packing(kind: str, n: int, seed: int, *, store: Store | None = None):
    """FB packing at phi = 0.90 (prepare with increment 1e-2, intermediate tol 1e-10, FIRE).

    One record ``ch4_start`` of ``store`` (default :class:`~thesis_repro.store.records.Store`).

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seed : int
        Seed of the initial configuration.
    store : Store, optional
        The result store.

    Returns
    -------
    Packing
        The stored start packing.

    Raises
    ------
    NotComputedError
        If the record is missing and the store may not compute.
    """
    par = start_params(kind, n, seed)
    rec = _store(store).get_or_compute(START_UNIT, par, start_unit, label=_start_label(par))
    return packing_from_arrays(rec.arrays)


def result_arrays(r: aqs.AQSResult) -> dict:
    """Arrays of an :class:`~thesis_repro.protocols.aqs.AQSResult` for its store record.

    Parameters
    ----------
    r : AQSResult
        A finished or interrupted run.

    Returns
    -------
    dict
        ``rec_<field>`` (records), ``ev<e>_<key>`` (events) and ``final_*`` (final packing), as in
        the module docstring.
    """
    arrays = {f"rec_{k}": np.asarray(v, float) for k, v in r.records.items()}
    for e, ev in enumerate(r.events):
        for k, v in ev.items():
            arrays[f"ev{e}_{k}"] = np.asarray(v)
    arrays.update(packing_arrays(r.packing, "final_"))
    return arrays


def result_from_record(rec) -> aqs.AQSResult:
    """Inverse of :func:`result_arrays` for a store record.

    Parameters
    ----------
    rec : Record
        The store record of a run (arrays and scalars ``config``, ``finished``, ``trials``,
        ``n_events``).

    Returns
    -------
    AQSResult
        The run, with ``meta = {"store_key": rec.key}`` (and ``stalled_at``, ``stall_from``
        for a run stopped by :attr:`~thesis_repro.protocols.aqs.AQSConfig.stall_trials`).
    """
    a = rec.arrays
    sc = rec.scalars
    records = {k[4:]: np.array(v) for k, v in a.items() if k.startswith("rec_")}
    events = []
    for e in range(int(sc["n_events"])):
        pre = f"ev{e}_"
        events.append({k[len(pre):]: np.array(v) for k, v in a.items() if k.startswith(pre)})
    meta = {"store_key": rec.key}
    meta.update({k: float(sc[k]) for k in ("stalled_at", "stall_from", "stopped_at_event")
                 if k in sc})
    return aqs.AQSResult(records, events, packing_from_arrays(a, "final_"),
                         aqs.AQSConfig(**sc["config"]), bool(sc["finished"]), int(sc["trials"]),
                         meta)


def run_unit(params: dict, inputs: dict) -> UnitResult:
    """Store unit ``ch4_aqs`` / ``ch4_branch``: one :func:`thesis_repro.protocols.aqs.run_aqs` call.

    Parameters
    ----------
    params : dict
        The record's parameters (:func:`run_params`).
    inputs : dict
        What is not a parameter: ``config`` (the :class:`~thesis_repro.protocols.aqs.AQSConfig`),
        ``start`` (the start Packing, or a function of no argument that gives it: called only when
        there is no checkpoint to resume) and ``checkpoint`` (path of the resumable checkpoint, or
        None on a remote worker).

    Returns
    -------
    UnitResult
        :func:`result_arrays` of the run, its scalars and its status.
    """
    ck = inputs.get("checkpoint")
    start = None
    if ck is None or not Path(ck).exists():
        start = inputs["start"]() if callable(inputs["start"]) else inputs["start"]
    r = aqs.run_aqs(start, model_for(params["kind"]), inputs["config"], checkpoint=ck)
    sc = dict(config=config_params(r.config), finished=r.finished, trials=r.trials,
              n_events=len(r.events))
    if "stalled_at" in r.meta:                 # stopped by AQSConfig.stall_trials
        sc.update(stalled_at=r.meta["stalled_at"], stall_from=r.meta["stall_from"])
    if "stopped_at_event" in r.meta:           # stopped by AQSConfig.max_events
        sc.update(stopped_at_event=r.meta["stopped_at_event"])
    return UnitResult(result_arrays(r),
                      scalars=sc,
                      status=dict(converged=bool(r.finished), finished=bool(r.finished),
                                  trials=r.trials, events=len(r.events)))


def _run_label(unit: str, par: dict) -> str:
    import json

    from thesis_repro.store.records import canonical
    return f"{unit} {json.dumps(canonical(par), sort_keys=True)}"


def _stored_run(st: Store, unit: str, par: dict, start, cfg) -> aqs.AQSResult:
    """The record of one run, loaded or computed with :func:`run_unit` (resumable checkpoint
    in the store folder while it runs, removed once the record is written); ``start`` as in
    :func:`run_unit`."""
    ck = st.checkpoint_path(unit, par) if st.computing() else None
    rec = st.get_or_compute(unit, par, run_unit,
                            dict(config=cfg, start=start, checkpoint=None if ck is None else str(ck)),
                            label=_run_label(unit, par))
    if ck is not None:
        ck.unlink(missing_ok=True)
    r = result_from_record(rec)
    r.meta.update(store_key=rec.key, cpu_time_s=rec.meta.get("cpu_time_s"))
    return r


def _cfg(gamma_max, dgamma_in, th, eig, criterion="thesis", stall_trials=None,
         max_events=None):
    return aqs.AQSConfig(dgamma_in=dgamma_in, dgamma_th=th, gamma_max=gamma_max,
                         eig_expansion=eig, jacobian_g=True, plastic_criterion=criterion,
                         stall_trials=stall_trials, max_events=max_events)


def run_params(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
               dgamma_in: float = 1e-4, eig: bool = False, criterion: str = "thesis",
               max_events: int | None = None):
    """Store parameters and AQSConfig of the :func:`coarse_run` record of one sample.

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seed : int
        Seed of the start packing.
    gamma_max : float
        Final strain [dimensionless].
    dgamma_th : float
        Refinement threshold Delta gamma_Th [dimensionless].
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    eig : bool
        Also evaluate g by the eigen-expansion (dense, small N).
    criterion : str
        :attr:`~thesis_repro.protocols.aqs.AQSConfig.plastic_criterion`; the default "thesis"
        keeps the store keys of runs made before the option existed.
    max_events : int, optional
        :attr:`~thesis_repro.protocols.aqs.AQSConfig.max_events` (part of the key only when
        set).

    Returns
    -------
    params : dict
        The record's parameters.
    config : AQSConfig
        The run's configuration.
    """
    cfg = _cfg(gamma_max, dgamma_in, dgamma_th, eig, criterion, max_events=max_events)
    par = dict(kind=kind, n=int(n), seed=int(seed), config=config_params(cfg),
               start=start_params(kind, n, seed))
    return par, cfg


def coarse_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
               dgamma_in: float = 1e-4, eig: bool = False, criterion: str = "thesis", *,
               max_events: int | None = None, store: Store | None = None) -> aqs.AQSResult:
    """AQS from the start packing (record ``ch4_aqs`` of ``store``).

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seed : int
        Seed of the start packing.
    gamma_max : float
        Final strain [dimensionless].
    dgamma_th : float
        Refinement threshold Delta gamma_Th [dimensionless].
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    eig : bool
        Also evaluate g by the eigen-expansion (dense, small N).
    criterion : str
        The plastic criterion (:func:`run_params`).
    max_events : int, optional
        Stop at this many events (:func:`run_params`).
    store : Store, optional
        The result store (default :class:`~thesis_repro.store.records.Store`).

    Returns
    -------
    AQSResult
        The stored run.

    Raises
    ------
    NotComputedError
        If the record is missing and the store may not compute.
    """
    st = _store(store)
    par, cfg = run_params(kind, n, seed, gamma_max, dgamma_th, dgamma_in, eig, criterion,
                          max_events)
    return _stored_run(st, RUN_UNIT, par, lambda: start_packing(kind, n, seed, store=st), cfg)


def coarse_runs(kind: str, n: int, seeds, gamma_max: float, dgamma_th: float = 1e-4,
                dgamma_in: float = 1e-4, eig: bool = False, *, criterion: str = "thesis",
                store: Store | None = None, workers: int | None = None,
                scheduler: str | None = None, progress: bool = False) -> dict:
    """:func:`coarse_run` for every sample of ``seeds``.

    Stored samples are loaded; the missing ones are computed by
    :func:`thesis_repro.store.sweep.run_sweep` (one sample per unit): serially in this process, or
    on a local process pool / Dask cluster when ``workers`` > 1 or ``scheduler`` is given, or the
    settings ask for one (:func:`thesis_repro.store.sweep.executor_args`).  Their start packings
    are records too, computed first (in parallel over the samples).  The calling process writes
    every record as each sample finishes, so an interrupted sweep keeps every finished sample;
    on a local pool each run also checkpoints to the store folder and resumes from it.  The
    arithmetic is the serial one in another process: the records are bit for bit those of the
    serial run (tests/test_ch4_parallel.py).

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seeds : iterable of int
        Seeds of the samples.
    gamma_max : float
        Final strain [dimensionless].
    dgamma_th : float
        Refinement threshold Delta gamma_Th [dimensionless].
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    eig : bool
        Also evaluate g by the eigen-expansion (dense, small N).
    criterion : str
        The plastic criterion (default the thesis's; "rearrangement" is the opt-in one of
        :mod:`thesis_repro.protocols.aqs`, a separate record).
    store : Store, optional
        The result store.
    workers : int, optional
        Number of worker processes.
    scheduler : str, optional
        Dask scheduler address.
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        ``{seed: AQSResult}``.

    Raises
    ------
    NotComputedError
        If a record is missing and the store may not compute.
    RuntimeError
        If a sample failed (the other samples are stored first).
    """
    from thesis_repro.store.records import unit_key
    st = _store(store)
    seeds = [int(s) for s in seeds]
    ex = executor_args(workers, scheduler)
    local = ex["scheduler"] is None
    runs = {s: run_params(kind, n, s, gamma_max, dgamma_th, dgamma_in, eig, criterion)
            for s in seeds}
    starts = {}
    if st.computing():
        absent = [s for s in seeds
                  if not st.paths(RUN_UNIT, unit_key(RUN_UNIT, runs[s][0]))[1].exists()]
        pts = [start_params(kind, n, s) for s in absent]
        res = run_sweep(start_unit, pts, name=START_UNIT, store=st, **ex, progress=False,
                        label=_start_label).raise_on_failure()
        starts = {p["seed"]: rec for p, rec in zip(pts, res.records)}

    def inputs(par):
        s = par["seed"]
        ck = st.checkpoint_path(RUN_UNIT, par) if local else None
        start = (packing_from_arrays(starts[s].arrays) if s in starts
                 else start_packing(kind, n, s, store=st))
        return dict(config=runs[s][1], start=start, checkpoint=None if ck is None else str(ck))

    res = run_sweep(run_unit, [runs[s][0] for s in seeds], name=RUN_UNIT, store=st, **ex,
                    progress=bool(progress), desc=f"ch4 N={n}", inputs=inputs,
                    label=lambda p: f"{RUN_UNIT} kind={kind} N={n} seed={p['seed']} "
                                    f"gamma_max={gamma_max:g} Delta gamma_Th={dgamma_th:g}")
    for s, rec in zip(seeds, res.records):
        if rec is not None and local:
            st.checkpoint_path(RUN_UNIT, runs[s][0]).unlink(missing_ok=True)
    res.raise_on_failure()
    out = {}
    for s, rec in zip(seeds, res.records):
        out[s] = result_from_record(rec)
        out[s].meta = {"store_key": rec.key, "cpu_time_s": rec.meta.get("cpu_time_s")}
    return out


#: store unit of a run's path without the event states: the fields Figs 4.1 and 4.9 draw (a
#: coarse run to gamma = 0.5 with its 300-odd event states is 4-25 MB at N = 128, its path
#: ~0.3 MB)
SLIM_UNIT = "ch4_aqs_slim"


def run_without_states(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
                       dgamma_in: float = 1e-4, *, store: Store | None = None) -> aqs.AQSResult:
    """:func:`coarse_run` without its event states (record ``ch4_aqs_slim``).

    The record keeps every per-step field, the final packing and each event's scalars, and
    leaves out the states at gamma_c- and gamma_c+ (most of a run's bytes: 24 MB of a 25 MB run
    with 1,200 events), for studies that read the path and the end state only (App. F's Err).
    It is derived from the run's record (computed if absent and the store may compute) and
    written only when the store may compute.

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seed : int
        Seed of the start packing.
    gamma_max : float
        Final strain [dimensionless].
    dgamma_th : float
        Refinement threshold Delta gamma_Th [dimensionless].
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    store : Store, optional
        The result store.

    Returns
    -------
    AQSResult
        The run (:func:`result_from_record`), with ``events`` holding only ``scalars``
        (:data:`thesis_repro.protocols.aqs.EVENT_SCALARS`) and ``meta["slim"] = True``.

    Raises
    ------
    NotComputedError
        If neither this record nor the run is stored and the store may not compute.
    """
    st = _store(store)
    run_par, _ = run_params(kind, n, seed, gamma_max, dgamma_th, dgamma_in)
    par = dict(run=run_par)
    rec = st.load(SLIM_UNIT, par)
    if rec is None:
        r = coarse_run(kind, n, seed, gamma_max, dgamma_th, dgamma_in, store=st)
        if not st.computing():
            r.events = [{"scalars": ev["scalars"]} for ev in r.events]
            r.meta["slim"] = True
            return r
        # the run's record (result_arrays) without the events' states: their scalars stay
        arrays = {k: v for k, v in result_arrays(r).items()
                  if not k.startswith("ev") or k.endswith("_scalars")}
        rec = st.save(SLIM_UNIT, par, arrays, scalars=dict(
            config=config_params(r.config), finished=r.finished, trials=r.trials,
            n_events=len(r.events), derived_from=f"{RUN_UNIT}/{r.meta.get('store_key')}"),
            cpu_time_s=r.meta.get("cpu_time_s"))
    r = result_from_record(rec)
    r.meta.update(slim=True, cpu_time_s=rec.meta.get("cpu_time_s"))
    return r

PATH_UNIT = "ch4_path"
#: per-step fields kept by :func:`path_summaries` (``rec_<field>`` of the run's record)
PATH_FIELDS = ("gamma", "sigma", "sigma_th", "g_sim", "g_th", "lambda_min", "contacts", "event")


def path_summaries(kind: str, n: int, seeds, gamma_max: float, dgamma_th: float = 1e-4,
                   dgamma_in: float = 1e-4, *, criterion: str = "thesis",
                   store: Store | None = None, workers: int | None = None,
                   scheduler: str | None = None) -> dict:
    """The paths of :func:`coarse_runs` without their event states (record ``ch4_path``).

    Each sample's summary is a record of its own (parameters: the run's, and the fields kept),
    derived from the run's record, so a store can ship the paths of many samples without
    their event states.  A missing summary is derived from the stored run (computed if
    absent and the store may compute); it is written only when the store may compute.

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seeds : iterable of int
        Seeds of the samples.
    gamma_max : float
        Final strain [dimensionless].
    dgamma_th : float
        Refinement threshold Delta gamma_Th [dimensionless].
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    criterion : str
        The plastic criterion (:func:`run_params`).
    store : Store, optional
        The result store.
    workers : int, optional
        Number of worker processes (for runs that are computed).
    scheduler : str, optional
        Dask scheduler address.

    Returns
    -------
    dict
        ``{seed: {field: array}}`` with the :data:`PATH_FIELDS` (per accepted step; strains
        dimensionless, stresses and rigidities [k_N]), ``event_scalars`` ((events, 8): the
        :data:`thesis_repro.protocols.aqs.EVENT_SCALARS` of each event) and ``finished``.

    Raises
    ------
    NotComputedError
        If neither the summary nor the run is stored and the store may not compute.
    """
    from thesis_repro.store.records import NotComputedError
    st = _store(store)
    seeds = [int(s) for s in seeds]
    pars = {s: dict(run=run_params(kind, n, s, gamma_max, dgamma_th, dgamma_in,
                                   criterion=criterion)[0], fields=list(PATH_FIELDS))
            for s in seeds}
    out = {s: rec.arrays for s in seeds if (rec := st.load(PATH_UNIT, pars[s])) is not None}
    need = [s for s in seeds if s not in out]
    if need:
        try:
            R = coarse_runs(kind, n, need, gamma_max, dgamma_th, dgamma_in,
                            criterion=criterion, store=st, workers=workers, scheduler=scheduler)
        except NotComputedError as e:
            raise NotComputedError(f"{PATH_UNIT} of N={n} seeds {need}: {e}") from e
        for s in need:
            r = R[s]
            arr = {f: np.asarray(r.records[f], float) for f in PATH_FIELDS}
            arr["event_scalars"] = np.array([np.asarray(ev["scalars"], float)
                                             for ev in r.events]).reshape(-1, 8)
            arr["finished"] = np.bool_(r.finished)
            if st.computing():
                # the CPU time of the run it summarises, so a store of summaries still
                # accounts for what the run cost (the derivation itself is milliseconds)
                st.save(PATH_UNIT, pars[s], arr, scalars=dict(trials=r.trials,
                                                              n_events=len(r.events)),
                        cpu_time_s=r.meta.get("cpu_time_s"))
            out[s] = arr
    return out


def branch_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float,
               coarse: aqs.AQSResult, dgamma_in: float = 1e-4, eig: bool = False,
               criterion: str = "thesis", *, store: Store | None = None,
               stall_trials: int | None = None):
    """Run with a finer Delta gamma_Th started at the coarse run's first gamma_c- state.

    One record ``ch4_branch`` of ``store`` (default :class:`~thesis_repro.store.records.Store`).

    Parameters
    ----------
    kind : str
        Kind of run (:func:`model_for`).
    n : int
        Number of grains.
    seed : int
        Seed of the start packing.
    gamma_max : float
        Final strain [dimensionless].
    dgamma_th : float
        Refinement threshold Delta gamma_Th of the branch [dimensionless].
    coarse : AQSResult
        The coarse run branched from.
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    eig : bool
        Also evaluate g by the eigen-expansion (dense, small N).
    criterion : str
        The plastic criterion (:func:`run_params`).
    store : Store, optional
        The result store.
    stall_trials : int, optional
        :attr:`~thesis_repro.protocols.aqs.AQSConfig.stall_trials` of the branch (None: no
        stall cap; part of the record's key only when set).

    Returns
    -------
    records : dict
        Records concatenated with the coarse prefix (identical by construction).
    events : list of dict
        The branch's events.
    result : AQSResult
        The branch's run.

    Raises
    ------
    ValueError
        If the coarse run has no plastic event.
    NotComputedError
        If the record is missing and ``THESIS_REPRO_NO_COMPUTE`` is set.
    """
    if not coarse.events:
        raise ValueError("the coarse run has no plastic event to branch from")
    ev = coarse.events[0]
    g0 = float(ev["scalars"][0])
    cfg = _cfg(gamma_max, dgamma_in, dgamma_th, eig, criterion, stall_trials)
    par = dict(kind=kind, n=int(n), seed=int(seed), config=config_params(cfg),
               start=start_params(kind, n, seed), branch_from=config_params(coarse.config),
               at=round(g0, 12))
    r = _stored_run(_store(store), BRANCH_UNIT, par, packing_from_arrays(ev, "minus_"), cfg)
    k = int(np.flatnonzero(np.isclose(coarse.records["gamma"], g0, rtol=0, atol=1e-12))[0])
    # the branch's first record is the gamma_c- state itself (without its previous-state fields)
    rec = {f: np.concatenate([coarse.records[f][:k + 1], r.records[f][1:]]) for f in r.records}
    return rec, r.events, r


# ---------------------------------------------------------------------------------------------
# The chapter's figures as study calls (chapters/ch4_harmonic_aqs.py).

def chapter_runs(scale: str = "quick"):
    """The AQS runs of Chapter 4 at ``scale``.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    spec : QuickSpec
        :func:`quick_spec` of the scale.
    coarse : AQSResult
        The run with Delta gamma_Th = Delta gamma_in = 1e-4 (Sec. 4.2).
    fine : dict
        The path of its branch refined to Delta gamma_Th = 1e-8 under the thesis's criterion
        (:func:`fine_branch_summaries`: the :data:`PATH_FIELDS` per accepted state, the coarse
        prefix included, and ``event_scalars``), without the event states, which a figure of
        the path does not need (~70 MB at the paper scale).
    fine_events : list of Event
        The named scalars of the branch's events.
    """
    spec = quick_spec(scale)
    coarse = coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
    fine = fine_branch_summaries(scale)["thesis"]
    events = [Event(*map(float, row)) for row in np.asarray(fine["event_scalars"]).reshape(-1, 8)]
    return spec, coarse, fine, events


def maps_event(scale: str = "quick"):
    """The events of the run drawn in Figs 4.4-4.6, resolved to Delta gamma_Th = 1e-8.

    Where the maps' N (``maps_n``, the thesis: 1024) is the chapter's sample's N, these are the
    events of :func:`fine_branches`' thesis branch.  Otherwise a run of N = ``maps_n`` grains
    (seed ``seed``) is sheared with Delta gamma_Th = 1e-4 until its first plastic event (at most
    to ``maps_gamma_max`` of :data:`thesis_repro.studies.scales.CH4`), and a branch with
    Delta gamma_Th = 1e-8 from its first gamma_c- to gamma_c- + 2e-4 (the crossing coarse step
    and one more) resolves the first event; both are records of the store.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    spec : QuickSpec
        :func:`quick_spec` of the scale (``maps_n`` is the maps' N).
    events : list of dict
        The resolved events (states at gamma_c- and gamma_c+ included) of the maps' run.

    Raises
    ------
    ValueError
        If the coarse run of the maps has no plastic event below ``maps_gamma_max``.
    """
    from thesis_repro.studies.scales import ch4_params
    spec = quick_spec(scale)
    if spec.maps_n == spec.n:
        return spec, fine_branches(scale)["thesis"][1]
    gmax = ch4_params(scale)["maps_gamma_max"]
    coarse = coarse_run("harmonic", spec.maps_n, spec.seed, gmax, max_events=1)
    if not coarse.events:
        raise ValueError(f"the N = {spec.maps_n} run of Figs 4.4-4.6 has no plastic event below "
                         f"gamma = {gmax}; raise maps_gamma_max in scales.CH4")
    g0 = float(coarse.events[0]["scalars"][0])
    _, events, _ = branch_run("harmonic", spec.maps_n, spec.seed, round(g0 + 2e-4, 12), 1e-8,
                              coarse, stall_trials=spec.fine_stall_trials)
    return spec, events


def sample_average(paths: dict, gamma_max: float, dgamma_in: float) -> dict:
    """Mean and spread over samples of the simulated and theoretical rigidity on the strain grid
    (Fig. 4.9).

    Each sample's path (:func:`path_summaries`) is put on the grid 0, dgamma_in, ...,
    gamma_max; a sample contributes its simulated g (forward difference) only on its accepted
    steps without an event, and its theoretical g only on steps without an event (at an event
    step lambda_min can be <= 0, where the inverse Hessian of Eq. 4.49 has no meaning).

    Parameters
    ----------
    paths : dict
        ``{seed: path}`` with ``gamma``, ``g_sim``, ``g_th`` and ``event`` arrays.
    gamma_max, dgamma_in : float
        The strain grid [dimensionless].

    Returns
    -------
    dict
        ``gamma`` (grid), ``g_sim_mean``, ``g_sim_sd`` (sample standard deviation over the
        samples present at that strain, ddof = 0), ``g_th_mean`` [k_N] and ``count`` (samples
        with a simulated g there).
    """
    import warnings
    grid = np.round(np.arange(0.0, gamma_max + 1e-12, dgamma_in), 12)
    gs, gt = [], []
    for rr in paths.values():
        smooth = (rr["event"] == 0) & np.isfinite(rr["g_sim"])
        k = np.round(rr["gamma"], 12)
        a = np.full(grid.size, np.nan)
        b = np.full(grid.size, np.nan)
        idx = np.searchsorted(grid, k)
        on = (idx < grid.size) & (np.abs(grid[np.minimum(idx, grid.size - 1)] - k) < 1e-12)
        a[idx[on & smooth]] = rr["g_sim"][on & smooth]
        ev0 = rr["event"] == 0
        b[idx[on & ev0]] = rr["g_th"][on & ev0]
        gs.append(a)
        gt.append(b)
    gs, gt = np.array(gs), np.array(gt)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # strains where no sample has g
        return dict(gamma=grid, g_sim_mean=np.nanmean(gs, 0), g_sim_sd=np.nanstd(gs, 0),
                    g_th_mean=np.nanmean(gt, 0), count=np.isfinite(gs).sum(0))


def _branch_params(n, seed, gamma_max, dgamma_in, coarse_config, g0, criterion,
                   stall_trials) -> dict:
    """Store parameters of the :func:`branch_run` record started at gamma_c- = ``g0``."""
    cfg = _cfg(gamma_max, dgamma_in, 1e-8, False, criterion, stall_trials)
    return dict(kind="harmonic", n=int(n), seed=int(seed), config=config_params(cfg),
                start=start_params("harmonic", n, seed), branch_from=coarse_config,
                at=round(g0, 12))


def _fine_summary_params(scale, st):
    """The ``ch4_path`` parameters of the thesis's and the "rearrangement" fine branch, keyed
    by the coarse run's first event (read off its path summary)."""
    spec = quick_spec(scale)
    cpar, _ = run_params("harmonic", spec.n, spec.seed, spec.gamma_max)
    coarse = path_summaries("harmonic", spec.n, [spec.seed], spec.gamma_max,
                            dgamma_in=spec.dgamma_in, store=st)[spec.seed]
    ev = np.asarray(coarse["event_scalars"]).reshape(-1, 8)
    if not ev.shape[0]:
        raise ValueError("the coarse run has no plastic event to branch from")
    g0 = Event(*map(float, ev[0])).gamma_minus
    return [dict(branch=_branch_params(spec.n, spec.seed, spec.gamma_max, spec.dgamma_in,
                                       cpar["config"], g0, crit, spec.fine_stall_trials),
                 fields=list(PATH_FIELDS)) for crit in ("thesis", "rearrangement")]


def fine_branch_params(scale: str = "quick", *, store: Store | None = None) -> list:
    """The ``ch4_path`` parameters of the branch summaries :func:`fine_branch_summaries`
    reads: the thesis criterion's, and the "rearrangement" one when the thesis's summary in
    ``store`` says that branch stalled.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.
    store : Store, optional
        The result store (the coarse run's summary is read from it).

    Returns
    -------
    list of dict
    """
    st = _store(store)
    th, rr = _fine_summary_params(scale, st)
    rec = st.load(PATH_UNIT, th)
    return [th, rr] if rec is not None and "stalled_at" in rec.arrays else [th]


def fine_branch_summaries(scale: str = "quick", *, store: Store | None = None) -> dict:
    """The paths of :func:`fine_branches` without their event states (records ``ch4_path``).

    Parameters as in :func:`path_summaries`: each branch's summary is a record keyed by the
    branch's parameters and the fields kept, derived from the branch's record (computed if
    absent and the store may compute), so a store can ship Fig. 4.2's branches without their
    event states (~70 MB for the thesis criterion's branch at the paper scale).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.
    store : Store, optional
        The result store.

    Returns
    -------
    dict
        ``{"thesis": arrays, "rearrangement": arrays}`` ("rearrangement" only where the thesis's
        branch stalled): the :data:`PATH_FIELDS` over the accepted states (the coarse run's
        prefix included), ``event_scalars`` (n_events, 8), ``finished`` and, for a stalled
        branch, ``stalled_at`` and ``stall_from``.
    """
    from thesis_repro.store.records import NotComputedError
    st = _store(store)
    out = {}
    for crit, par in zip(("thesis", "rearrangement"), _fine_summary_params(scale, st)):
        rec = st.load(PATH_UNIT, par)
        if rec is not None:
            out[crit] = rec.arrays
        else:
            try:
                full = fine_branches(scale)
            except NotComputedError as e:
                raise NotComputedError(f"{PATH_UNIT} of the {crit} branch: {e}") from e
            records, events, r = full[crit]
            arr = {f: np.asarray(records[f], float) for f in PATH_FIELDS}
            arr["event_scalars"] = np.array([np.asarray(e["scalars"], float)
                                             for e in events]).reshape(-1, 8)
            arr["finished"] = np.bool_(r.finished)
            for k in ("stalled_at", "stall_from"):
                if k in r.meta:
                    arr[k] = np.float64(r.meta[k])
            if st.computing():
                # the branch's CPU time, and which record it is (provenance counts it once)
                st.save(PATH_UNIT, par, arr, scalars=dict(
                    trials=r.trials, n_events=len(events),
                    derived_from=f"{BRANCH_UNIT}/{r.meta.get('store_key')}"),
                    cpu_time_s=r.meta.get("cpu_time_s"))
            out[crit] = arr
        if "stalled_at" not in out[crit]:
            break
    return out


def fine_branches(scale: str = "quick") -> dict:
    """The Delta gamma_Th = 1e-8 branch of Fig. 4.2 under the thesis's plastic criterion and,
    where that one stalls (:attr:`~thesis_repro.protocols.aqs.AQSConfig.stall_trials`), under
    the opt-in "rearrangement" criterion beside it.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    dict
        ``{"thesis": (records, events, result), "rearrangement": (...)}`` as
        :func:`branch_run` returns them; "rearrangement" only when the thesis's branch stalled
        (its ``result.meta["stalled_at"]`` says where).
    """
    spec = quick_spec(scale)
    coarse = coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
    out = {"thesis": branch_run("harmonic", spec.n, spec.seed, spec.gamma_max, 1e-8, coarse,
                                stall_trials=spec.fine_stall_trials)}
    if "stalled_at" in out["thesis"][2].meta:
        out["rearrangement"] = branch_run("harmonic", spec.n, spec.seed, spec.gamma_max, 1e-8,
                                          coarse, criterion="rearrangement",
                                          stall_trials=spec.fine_stall_trials)
    return out


def smooth_steps(R: dict) -> np.ndarray:
    """Mask of the accepted steps without an event and without any contact created or broken.

    Also none broken by the affine step: where sigma_th (Eq. 4.51) and g (Eq. 4.49) are meant to
    follow the simulation.  The start state (no previous state) is excluded.

    Parameters
    ----------
    R : dict
        A run's records (``event``, ``created``, ``broken``, ``affine_broken``).

    Returns
    -------
    ndarray of bool
        One entry per record.
    """
    ok = (R["event"] == 0) & (R["created"] == 0) & (R["broken"] == 0) & (R["affine_broken"] == 0)
    ok[0] = False
    return ok


def stress_agreement(R: dict) -> dict:
    """|sigma_th - sigma| [k_N] on smooth steps (max) and at events (min, max) of a run.

    Parameters
    ----------
    R : dict
        A run's records (``sigma_th``, ``sigma`` and the fields of :func:`smooth_steps`).

    Returns
    -------
    dict
        ``smooth`` (number of smooth steps), ``steps``, ``max_smooth``, ``min_event`` and
        ``max_event`` [k_N] (NaN without events).
    """
    ok = smooth_steps(R)
    err = np.abs(R["sigma_th"] - R["sigma"])
    ev = R["event"] > 0
    return {"smooth": int(ok.sum()), "steps": len(ok) - 1, "max_smooth": float(err[ok].max()),
            "min_event": float(err[ev].min()) if ev.any() else float("nan"),
            "max_event": float(err[ev].max()) if ev.any() else float("nan")}


def _without_translation(p, u):
    """``u`` (3N,) minus the mass-weighted mean translation of the grains [d] (the uniform
    translation is an exact zero mode, C21; fields are compared modulo it)."""
    u = u.reshape(p.n, 3).copy()
    u[:, :2] -= (p.mass @ u[:, :2]) / p.mass.sum()
    return u.ravel()


def first_event_fields(spec, fine_events) -> dict:
    """Modes and displacements at the first resolved event (Figs. 4.4–4.6).

    Every field is taken modulo the rigid translation.  The relaxed strained state is one record
    of the store (unit ``ch4_fig45_strained``).

    Parameters
    ----------
    spec : QuickSpec
        The study's sizes (part of the record key).
    fine_events : list of dict
        The events of the refined branch, with their states (:func:`maps_event`).

    Returns
    -------
    dict
        The states ``minus`` (gamma_c-) and ``plus`` (gamma_c+); ``lambda_minus``,
        ``lambda_plus`` [k_N] and unit eigenvectors ``v_minus``, ``v_plus`` (3N,) of the lowest
        Hessian mode (Eq. 4.20); the non-affine rate |dq/dgamma> at gamma_c+ of the Hessian theory
        (``u_hessian``, Eq. 4.37), of the exact kernel Jacobian (``u_jacobian``) and of the
        simulation (``u_sim``: [q(gamma_c+ + 1e-8) - q(gamma_c+)] / 1e-8 minus the affine rate
        (y, 0, 0)) [d]; and ``dq`` the non-affine displacement across the event [d].

    Raises
    ------
    RuntimeError
        If the relaxation after the 1e-8 strain step does not reach F_Th.
    """
    from thesis_repro.store.cached import cached
    from thesis_repro.analysis.rigidity import lambda_min, rigidity
    from thesis_repro.protocols.prepare import step_strain
    from thesis_repro.protocols.relax import relax_to_fb

    model = model_for("harmonic")
    ev = fine_events[0]
    pm, pp = aqs.unpack_state(ev, "minus_"), aqs.unpack_state(ev, "plus_")
    lm, vm = lambda_min(pm, model, return_vector=True)
    lp, vp = lambda_min(pp, model, return_vector=True)
    r_h = rigidity(pp, model, matrix="hessian", stress="sym")
    r_j = rigidity(pp, model, matrix="jacobian", stress="sym")

    def strained(p, dgamma=1e-8):
        q = p.copy()
        step_strain(q, dgamma)
        res = relax_to_fb(q, model, F_TH)
        if not res.converged:
            raise RuntimeError(f"relaxation after the 1e-8 strain step did not reach F_Th: {res}")
        return q

    q2 = cached("ch4_fig45_strained", {"spec": spec, "gamma_plus": float(pp.gamma),
                                       "dgamma": 1e-8}, strained, pp)
    du = (q2.q - pp.q) / 1e-8
    du[:, 0] -= pp.q[:, 1]                                  # affine rate (y_i, 0, 0)
    dq = pp.q - pm.q
    dq[:, 0] -= (pp.gamma - pm.gamma) * pm.q[:, 1]          # affine step across the event
    return {"minus": pm, "plus": pp, "lambda_minus": float(lm), "lambda_plus": float(lp),
            "v_minus": vm, "v_plus": vp,
            "u_hessian": _without_translation(pp, r_h.u),
            "u_jacobian": _without_translation(pp, r_j.u),
            "u_sim": _without_translation(pp, du.ravel()),
            "dq": _without_translation(pm, dq.ravel())}


def event_window(R: dict, coarse, before: float = 2e-3, after: float = 1.5e-3,
                 n_events: int | None = None) -> np.ndarray:
    """Mask of the strain window around the events of a run (Figs. 4.7–4.8).

    The window is [first gamma_c+ - before, last gamma_c+ + after] over the run's first
    ``n_events`` events (all when None).

    Parameters
    ----------
    R : dict
        A run's records (``gamma``).
    coarse : AQSResult
        The run whose events bound the window.
    before : float
        Strain before the first event [dimensionless].
    after : float
        Strain after the last event [dimensionless].
    n_events : int, optional
        How many of the first events the window holds (the thesis's Figs 4.7-4.8: two).

    Returns
    -------
    ndarray of bool
        One entry per record.
    """
    gev = [aqs.Event.of(e).gamma_plus for e in coarse.events[:n_events]]
    return (R["gamma"] >= min(gev) - before) & (R["gamma"] <= max(gev) + after)
