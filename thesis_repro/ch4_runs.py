"""AQS runs shared by the Chapter 4 / Appendix F–J chapters and validation, in the result store.

Every run is an :func:`thesis_repro.aqs.run_aqs` call.  A finished run is one record of the
result store (:class:`thesis_repro.store.Store`, root ``THESIS_REPRO_RESULTS``, default
``./results``): unit ``ch4_aqs`` (runs from the start packing) or ``ch4_branch`` (runs branched
at an event), parameters = kind, N, seed, the whole :class:`~thesis_repro.aqs.AQSConfig` (and
the branch point), arrays ``rec_<field>`` (records), ``ev<e>_<key>`` (events) and ``final_*``
(final packing, :func:`thesis_repro.aqs.pack_state`), status ``finished``/``trials``/``events``.
Start packings are records ``ch4_start``.  While a run is computed its resumable checkpoint is
the file ``<root>/_checkpoints/<unit>/<key>.npz`` (an interrupted run resumes from it, bit for
bit); it is removed once the record is written.  A checkpoint of the former layout
``<root>/ch4/<name>.npz`` is used as the checkpoint when present (so old caches are not
recomputed).  With ``THESIS_REPRO_NO_COMPUTE=1`` a missing record raises
:class:`~thesis_repro.store.NotComputedError` naming the run.

Branching: every run with the same start and Delta gamma_in is identical up to its first plastic
step at Delta gamma_in (the refinement only starts there).  Runs with a finer Delta gamma_Th are
therefore started from the gamma_c- state of the coarse run's first event (the state before the
plastic coarse step); the prefix of records is the coarse run's.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import aqs
from .aqs import Event, config_params  # noqa: F401  (Event: the chapters' view of events)
from .model import ContactModel, thesis_harmonic
from .protocols import F_TH, prepare
from .store import NotComputedError, Store, compute_enabled, unit_key

__all__ = ["results_dir", "QuickSpec", "quick_spec", "start_packing", "coarse_run",
           "coarse_runs", "run_params", "sample_unit", "branch_run", "model_for", "result_arrays", "result_from_record"]

START_UNIT, RUN_UNIT, BRANCH_UNIT = "ch4_start", "ch4_aqs", "ch4_branch"


def results_dir() -> str:
    """Folder for file caches of Chapter 4 helpers (``<THESIS_REPRO_RESULTS>/ch4``, created);
    the runs themselves are store records (module docstring)."""
    d = os.path.join(os.environ.get("THESIS_REPRO_RESULTS", "results"), "ch4")
    os.makedirs(d, exist_ok=True)
    return d


def _store() -> Store:
    return Store()


def _legacy(name: str) -> str:
    return os.path.join(os.environ.get("THESIS_REPRO_RESULTS", "results"), "ch4", name)


def _not_computed(what: str, st: Store) -> NotComputedError:
    return NotComputedError(f"{what} is not in the store {st.root} (THESIS_REPRO_NO_COMPUTE is "
                            "set; run `thesis-repro reproduce`)")


@dataclass(frozen=True)
class QuickSpec:
    """Sizes of the Chapter 4 study at one scale (a row of :data:`thesis_repro.scales.CH4`).

    ``seed``: the one sample of Figs 4.1-4.8, F.1, G.1-G.3; ``seeds``: the samples averaged in
    Fig. 4.9 (the thesis: 30); ``maps_n``: N of Figs 4.4-4.6 (the thesis: 1024)."""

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


def quick_spec(scale: str = "quick") -> QuickSpec:
    """The Chapter 4 study at ``scale`` (:data:`thesis_repro.scales.CH4`).

    quick: N = 128, one sample, gamma to 0.046 (two plastic events of seed 1); paper: N = 128,
    30 samples to gamma = 0.5 with Delta gamma_in = Delta gamma_Th = 1e-4 (Sec. 4.5, Figs 4.1,
    4.9), Delta gamma_Th down to 1e-10 (App. G), maps at N = 1024 (Figs 4.4-4.6)."""
    from .scales import ch4_params
    c = ch4_params(scale)
    return QuickSpec(c["n"], c["seed"], c["gamma_max"], c["dgamma_in"], tuple(c["th_list"]),
                     c["hertz_n"], c["hertz_seed"], c["hertz_gamma_max"], c["err_gamma_max"],
                     scale, tuple(c["seeds"]), c["maps_n"], c["fine_th"])


def model_for(kind: str) -> ContactModel:
    """"harmonic" (projection, the default kernel), "harmonic_noproj" (App. F's model),
    "hertz0" (frictionless Hertz control of App. G)."""
    if kind == "harmonic":
        return thesis_harmonic(1.0)
    if kind == "harmonic_noproj":
        return thesis_harmonic(1.0, projection=False)
    if kind == "hertz0":
        return ContactModel("hertz", kt=0.0)
    raise ValueError(f"kind must be 'harmonic', 'harmonic_noproj' or 'hertz0', got {kind!r}")


def start_params(kind: str, n: int, seed: int) -> dict:
    """Store parameters of the start packing (record ``ch4_start``)."""
    return dict(kind=kind, n=int(n), seed=int(seed), phi=0.90, increment=1e-2,
                tol_intermediate=1e-10, tol=F_TH, relax_method="fire")


def _make_start(kind: str, n: int, seed: int):
    """Compute the start packing of :func:`start_packing` (no store)."""
    return prepare(n, [0.90], model_for(kind), seed=seed, increment=1e-2, tol_intermediate=1e-10,
                   relax_method="fire")[0.9]


def _save_start(st: Store, par: dict, kind: str, p, wall: float, cpu: float | None = None):
    from .protocols import residual
    res = float(residual(p, model_for(kind)))
    st.save(START_UNIT, par, aqs.pack_state(p),
            status=dict(converged=bool(res < F_TH), residual=res, tol=F_TH), wall_time_s=wall,
            cpu_time_s=cpu)


def start_packing(kind: str, n: int, seed: int):
    """FB packing at phi = 0.90 (prepare with increment 1e-2, intermediate tol 1e-10, FIRE);
    one record ``ch4_start`` of the store."""
    st = _store()
    par = start_params(kind, n, seed)
    rec = st.load(START_UNIT, par)
    if rec is not None:
        return aqs.unpack_state(rec.arrays)
    old = _legacy(f"start_{kind}_N{n}_s{seed}.npz")
    t0, c0 = time.perf_counter(), time.process_time()
    adopted = os.path.exists(old)
    if adopted:                                   # former cache layout: adopt it
        with np.load(old, allow_pickle=False) as d:
            p = aqs.unpack_state(d)
    elif not compute_enabled():
        raise _not_computed(f"{START_UNIT} kind={kind} N={n} seed={seed}", st)
    else:
        p = _make_start(kind, n, seed)
    _save_start(st, par, kind, p, time.perf_counter() - t0,
                None if adopted else time.process_time() - c0)
    return p


def result_arrays(r: aqs.AQSResult) -> dict:
    """Arrays of an :class:`~thesis_repro.aqs.AQSResult` for its store record (module docstring)."""
    arrays = {f"rec_{k}": np.asarray(v, float) for k, v in r.records.items()}
    for e, ev in enumerate(r.events):
        for k, v in ev.items():
            arrays[f"ev{e}_{k}"] = np.asarray(v)
    arrays.update(aqs.pack_state(r.packing, "final_"))
    return arrays


def result_from_record(rec) -> aqs.AQSResult:
    """Inverse of :func:`result_arrays` for a store record."""
    a = rec.arrays
    sc = rec.scalars
    records = {k[4:]: np.array(v) for k, v in a.items() if k.startswith("rec_")}
    events = []
    for e in range(int(sc["n_events"])):
        pre = f"ev{e}_"
        events.append({k[len(pre):]: np.array(v) for k, v in a.items() if k.startswith(pre)})
    return aqs.AQSResult(records, events, aqs.unpack_state(a, "final_"),
                         aqs.AQSConfig(**sc["config"]), bool(sc["finished"]), int(sc["trials"]),
                         {"store_key": rec.key})


def _stored_run(unit: str, par: dict, legacy_name: str, start, model, cfg) -> aqs.AQSResult:
    """Load the record of a run or compute it (resumable checkpoint in the store folder)."""
    st = _store()
    rec = st.load(unit, par)
    if rec is not None:
        st.loaded += 1
        return result_from_record(rec)
    if not compute_enabled():
        raise _not_computed(f"{unit} {json.dumps(par, sort_keys=True, default=str)}", st)
    key = unit_key(unit, par)
    ck = _checkpoint_path(st, unit, par)
    old = _legacy(legacy_name + ".npz")
    use = str(ck) if (ck.exists() or not os.path.exists(old)) else old
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        r = aqs.run_aqs(start() if not os.path.exists(use) else None, model, cfg, checkpoint=use)
    except ValueError:
        if use == str(ck):
            raise
        use = str(ck)          # a former-layout checkpoint of another config: compute afresh
        r = aqs.run_aqs(start(), model, cfg, checkpoint=use)
    _save_run(st, unit, par, r, time.perf_counter() - t0, time.process_time() - c0, use)
    if use == str(ck):
        ck.unlink(missing_ok=True)
    r.meta = {"store_key": key}
    return r


def _checkpoint_path(st: Store, unit: str, par: dict) -> Path:
    ck = Path(st.root) / "_checkpoints" / unit / f"{unit_key(unit, par)}.npz"
    ck.parent.mkdir(parents=True, exist_ok=True)
    return ck


def _save_run(st: Store, unit: str, par: dict, r: aqs.AQSResult, wall: float, cpu: float,
              checkpoint: str):
    """Write the record of a finished run (the same record from the serial and the parallel
    path); ``cpu`` [s] is the CPU time of the process that computed it."""
    st.save(unit, par, result_arrays(r),
            scalars=dict(config=config_params(r.config), finished=r.finished, trials=r.trials,
                         n_events=len(r.events)),
            status=dict(converged=bool(r.finished), finished=bool(r.finished), trials=r.trials,
                        events=len(r.events), checkpoint=os.path.relpath(checkpoint, st.root)),
            wall_time_s=wall, cpu_time_s=cpu)
    st.computed += 1


def _cfg(gamma_max, dgamma_in, th, eig, criterion="thesis"):
    return aqs.AQSConfig(dgamma_in=dgamma_in, dgamma_th=th, gamma_max=gamma_max,
                         eig_expansion=eig, jacobian_g=True, plastic_criterion=criterion)


def run_params(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
               dgamma_in: float = 1e-4, eig: bool = False, criterion: str = "thesis"):
    """(store parameters, AQSConfig) of the :func:`coarse_run` record of one sample
    (``criterion``: :attr:`~thesis_repro.aqs.AQSConfig.plastic_criterion`; the default
    "thesis" keeps the store keys of runs made before the option existed)."""
    cfg = _cfg(gamma_max, dgamma_in, dgamma_th, eig, criterion)
    par = dict(kind=kind, n=int(n), seed=int(seed), config=config_params(cfg),
               start=start_params(kind, n, seed))
    return par, cfg


def coarse_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
               dgamma_in: float = 1e-4, eig: bool = False,
               criterion: str = "thesis") -> aqs.AQSResult:
    """AQS from the start packing (record ``ch4_aqs`` of the store).

    Raises
    ------
    NotComputedError
        If the record is missing and ``THESIS_REPRO_NO_COMPUTE`` is set.
    """
    m = model_for(kind)
    par, cfg = run_params(kind, n, seed, gamma_max, dgamma_th, dgamma_in, eig, criterion)
    name = f"aqs_{kind}_N{n}_s{seed}_g{gamma_max:g}_in{dgamma_in:g}_th{dgamma_th:g}_e{int(eig)}"
    if criterion != "thesis":
        name += f"_{criterion}"
    return _stored_run(RUN_UNIT, par, name, lambda: start_packing(kind, n, seed), m, cfg)


def sample_unit(task: dict) -> dict:
    """One sample's AQS run of :func:`coarse_runs`, executed on a worker (local process or Dask).

    ``task``: ``kind, n, seed, config`` (:class:`~thesis_repro.aqs.AQSConfig`), ``start``
    (packing arrays of the stored start record, or None: prepared here) and ``checkpoint``
    (path of the run's resumable checkpoint, or None on a remote worker).  The worker touches
    no store; it returns the start arrays it made (or None), the run's record arrays and its
    wall / CPU times [s] (CPU: :func:`time.process_time` of the worker process).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    made = None
    if task["start"] is None:
        p = _make_start(task["kind"], task["n"], task["seed"])
        made = aqs.pack_state(p)
    else:
        p = aqs.unpack_state(task["start"])
    t1, c1 = time.perf_counter(), time.process_time()
    ck = task.get("checkpoint")
    r = aqs.run_aqs(p if not (ck and os.path.exists(ck)) else None, model_for(task["kind"]),
                    task["config"], checkpoint=ck)
    return dict(start=made, start_wall=t1 - t0, start_cpu=c1 - c0, result=r,
                wall=time.perf_counter() - t1, cpu=time.process_time() - c1)


def coarse_runs(kind: str, n: int, seeds, gamma_max: float, dgamma_th: float = 1e-4,
                dgamma_in: float = 1e-4, eig: bool = False, *, criterion: str = "thesis",
                workers: int | None = None, scheduler: str | None = None,
                progress: bool = False) -> dict:
    """:func:`coarse_run` for every sample of ``seeds``: ``{seed: AQSResult}``.

    Stored samples are loaded; the missing ones run on the executor of
    :mod:`thesis_repro.sweep` (one sample per worker: a local process pool, or a Dask cluster
    with ``scheduler``) when ``workers`` > 1 or ``scheduler`` is given, or the environment asks
    for one (``thesis-repro --workers N`` / ``--scheduler``, as :func:`thesis_repro.ch3.run`);
    serially in this process otherwise.  The client writes every record (start packing and run,
    the same records as the serial path) as each sample finishes, so an interrupted sweep keeps
    every finished sample; on a local pool each run also checkpoints to the store folder and
    resumes from it.  The arithmetic is the serial one in another process: the records are bit
    for bit those of the serial run (tests/test_ch4_parallel.py).  ``criterion`` selects the
    plastic criterion (default the thesis's; "rearrangement" is the opt-in one of
    :mod:`thesis_repro.aqs`, a separate record).

    Raises
    ------
    NotComputedError
        If a record is missing and ``THESIS_REPRO_NO_COMPUTE`` is set.
    """
    import concurrent.futures as cf

    from .ch3 import _parallel_requested
    from .sweep import make_executor
    seeds = [int(s) for s in seeds]
    st = _store()
    out, missing = {}, []
    for seed in seeds:
        par, _ = run_params(kind, n, seed, gamma_max, dgamma_th, dgamma_in, eig, criterion)
        rec = st.load(RUN_UNIT, par)
        if rec is not None:
            st.loaded += 1
            out[seed] = result_from_record(rec)
        else:
            missing.append(seed)
    if missing and not compute_enabled():
        raise _not_computed(f"{RUN_UNIT} kind={kind} N={n} seeds={missing} gamma_max="
                            f"{gamma_max:g} Delta gamma_Th={dgamma_th:g}", st)
    parallel = (scheduler is not None or (workers is not None and workers > 1)
                or (workers is None and _parallel_requested()))
    if missing and not parallel:
        for seed in missing:
            out[seed] = coarse_run(kind, n, seed, gamma_max, dgamma_th, dgamma_in, eig,
                                   criterion)
        missing = []
    if missing:
        fac = make_executor(workers, scheduler)
        local = not fac.scheduler
        tasks = {}
        for seed in missing:
            par, cfg = run_params(kind, n, seed, gamma_max, dgamma_th, dgamma_in, eig, criterion)
            srec = st.load(START_UNIT, start_params(kind, n, seed))
            tasks[seed] = (par, dict(kind=kind, n=int(n), seed=seed, config=cfg,
                                     start=None if srec is None else dict(srec.arrays),
                                     checkpoint=str(_checkpoint_path(st, RUN_UNIT, par))
                                     if local else None))
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=len(tasks), desc=f"ch4 N={n} ({fac.kind})", unit="sample",
                       leave=False)
        ex = fac.new()
        try:
            futs = {ex.submit(sample_unit, t): seed for seed, (_, t) in tasks.items()}
            for fut in cf.as_completed(futs):
                seed = futs[fut]
                par, t = tasks[seed]
                res = fut.result()   # a failing sample raises here, after earlier ones were stored
                if res["start"] is not None:
                    _save_start(st, start_params(kind, n, seed), kind,
                                aqs.unpack_state(res["start"]), res["start_wall"],
                                res["start_cpu"])
                r = res["result"]
                ck = t["checkpoint"] or str(_checkpoint_path(st, RUN_UNIT, par))
                _save_run(st, RUN_UNIT, par, r, res["wall"], res["cpu"], ck)
                if t["checkpoint"]:
                    Path(t["checkpoint"]).unlink(missing_ok=True)
                r.meta = {"store_key": unit_key(RUN_UNIT, par)}
                out[seed] = r
                if bar is not None:
                    bar.update(1)
        finally:
            ex.shutdown(wait=True)
            fac.close()
            if bar is not None:
                bar.close()
    return {seed: out[seed] for seed in seeds}


def branch_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float,
               coarse: aqs.AQSResult, dgamma_in: float = 1e-4, eig: bool = False,
               criterion: str = "thesis"):
    """Run with a finer Delta gamma_Th started at the coarse run's first gamma_c- state
    (record ``ch4_branch`` of the store).

    Returns
    -------
    (records, events, result): records concatenated with the coarse prefix (identical by
    construction), the branch's events and its :class:`~thesis_repro.aqs.AQSResult`.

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
    g0 = aqs.Event.of(ev).gamma_minus
    m = model_for(kind)
    cfg = _cfg(gamma_max, dgamma_in, dgamma_th, eig, criterion)
    name = (f"branch_{kind}_N{n}_s{seed}_at{g0:.6f}_g{gamma_max:g}_in{dgamma_in:g}"
            f"_th{dgamma_th:g}_e{int(eig)}" + ("" if criterion == "thesis" else f"_{criterion}"))
    par = dict(kind=kind, n=int(n), seed=int(seed), config=config_params(cfg),
               start=start_params(kind, n, seed), branch_from=config_params(coarse.config),
               at=round(g0, 12))
    r = _stored_run(BRANCH_UNIT, par, name, lambda: aqs.unpack_state(ev, "minus_"), m, cfg)
    k = int(np.flatnonzero(np.isclose(coarse.records["gamma"], g0, rtol=0, atol=1e-12))[0])
    # the branch's first record is the gamma_c- state itself (without its previous-state fields)
    rec = {f: np.concatenate([coarse.records[f][:k + 1], r.records[f][1:]]) for f in r.records}
    return rec, r.events, r


# ---------------------------------------------------------------------------------------------
# The chapter's figures as study calls (chapters/ch4_harmonic_aqs.py).

def chapter_runs(scale: str = "quick"):
    """The AQS runs of Chapter 4 at ``scale``: ``(spec, coarse, fine, fine_events)``.

    ``coarse`` the run with Delta gamma_Th = Delta gamma_in = 1e-4 (Sec. 4.2), ``fine`` the
    records and ``fine_events`` the events of its branch refined to Delta gamma_Th = 1e-8
    (:func:`branch_run`); all are records of the store."""
    spec = quick_spec(scale)
    coarse = coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
    fine, fine_events, _ = branch_run("harmonic", spec.n, spec.seed, spec.gamma_max, 1e-8,
                                      coarse)
    return spec, coarse, fine, fine_events


def smooth_steps(R: dict) -> np.ndarray:
    """Mask of the accepted steps without an event and without any contact created or broken
    (also none broken by the affine step): where sigma_th (Eq. 4.51) and g (Eq. 4.49) are meant
    to follow the simulation.  The start state (no previous state) is excluded."""
    ok = (R["event"] == 0) & (R["created"] == 0) & (R["broken"] == 0) & (R["affine_broken"] == 0)
    ok[0] = False
    return ok


def stress_agreement(R: dict) -> dict:
    """|sigma_th - sigma| [k_N/d] on smooth steps (max) and at events (min, max) of a run."""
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

    Returns the states ``minus`` (gamma_c-) and ``plus`` (gamma_c+); ``lambda_minus``,
    ``lambda_plus`` [k_N] and unit eigenvectors ``v_minus``, ``v_plus`` (3N,) of the lowest
    Hessian mode (Eq. 4.20); the non-affine rate |dq/dgamma> at gamma_c+ of the Hessian theory
    (``u_hessian``, Eq. 4.37), of the exact kernel Jacobian (``u_jacobian``) and of the
    simulation (``u_sim``: [q(gamma_c+ + 1e-8) - q(gamma_c+)] / 1e-8 minus the affine rate
    (y, 0, 0)) [d]; and ``dq`` the non-affine displacement across the event [d].  Every field
    is taken modulo the rigid translation.  The relaxed strained state is one record of the
    store (unit ``ch4_fig45_strained``).
    """
    from .cached import cached
    from .rigidity import lambda_min, rigidity
    from .protocols import step_strain
    from .relaxers import relax_to_fb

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


def event_window(R: dict, coarse, before: float = 2e-3, after: float = 1.5e-3) -> np.ndarray:
    """Mask of the strain window [first gamma_c+ - before, last gamma_c+ + after] around the
    events of a run (Figs. 4.7–4.8)."""
    gev = [aqs.Event.of(e).gamma_plus for e in coarse.events]
    return (R["gamma"] >= min(gev) - before) & (R["gamma"] <= max(gev) + after)
