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
from .aqs import config_params
from .model import ContactModel, thesis_harmonic
from .protocols import F_TH, prepare
from .store import NotComputedError, Store, compute_enabled, unit_key

__all__ = ["results_dir", "QuickSpec", "quick_spec", "start_packing", "coarse_run",
           "branch_run", "model_for", "result_arrays", "result_from_record"]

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
    """Sizes of the Chapter 4 study (SPEC §6)."""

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


def quick_spec(scale: str = "quick") -> QuickSpec:
    """quick: N = 128, one sample, gamma to 0.046 (two plastic events of seed 1);
    paper: N = 128 to gamma = 0.5 (per sample; the thesis averages 30)."""
    if scale == "quick":
        return QuickSpec(128, 1, 0.046, 1e-4, (1e-4, 1e-5, 1e-6, 1e-7, 1e-8), 64, 1, 0.03,
                         0.01, scale)
    if scale == "paper":
        return QuickSpec(128, 1, 0.5, 1e-4, (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10), 128,
                         1, 0.1, 0.5, scale)
    raise ValueError(f"scale must be 'quick' or 'paper', got {scale!r}")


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


def start_packing(kind: str, n: int, seed: int):
    """FB packing at phi = 0.90 (prepare with increment 1e-2, intermediate tol 1e-10, FIRE);
    one record ``ch4_start`` of the store."""
    st = _store()
    par = start_params(kind, n, seed)
    rec = st.load(START_UNIT, par)
    if rec is not None:
        return aqs.unpack_state(rec.arrays)
    old = _legacy(f"start_{kind}_N{n}_s{seed}.npz")
    t0 = time.perf_counter()
    if os.path.exists(old):                       # former cache layout: adopt it
        with np.load(old, allow_pickle=False) as d:
            p = aqs.unpack_state(d)
    elif not compute_enabled():
        raise _not_computed(f"{START_UNIT} kind={kind} N={n} seed={seed}", st)
    else:
        m = model_for(kind)
        p = prepare(n, [0.90], m, seed=seed, increment=1e-2, tol_intermediate=1e-10,
                    relax_method="fire")[0.9]
    from .protocols import residual
    res = float(residual(p, model_for(kind)))
    st.save(START_UNIT, par, aqs.pack_state(p),
            status=dict(converged=bool(res < F_TH), residual=res, tol=F_TH),
            wall_time_s=time.perf_counter() - t0)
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
    ck = Path(st.root) / "_checkpoints" / unit / f"{key}.npz"
    ck.parent.mkdir(parents=True, exist_ok=True)
    old = _legacy(legacy_name + ".npz")
    use = str(ck) if (ck.exists() or not os.path.exists(old)) else old
    t0 = time.perf_counter()
    try:
        r = aqs.run_aqs(start() if not os.path.exists(use) else None, model, cfg, checkpoint=use)
    except ValueError:
        if use == str(ck):
            raise
        use = str(ck)          # a former-layout checkpoint of another config: compute afresh
        r = aqs.run_aqs(start(), model, cfg, checkpoint=use)
    wall = time.perf_counter() - t0
    st.save(unit, par, result_arrays(r),
            scalars=dict(config=config_params(cfg), finished=r.finished, trials=r.trials,
                         n_events=len(r.events)),
            status=dict(converged=bool(r.finished), finished=bool(r.finished), trials=r.trials,
                        events=len(r.events), checkpoint=os.path.relpath(use, st.root)),
            wall_time_s=wall)
    st.computed += 1
    if use == str(ck):
        ck.unlink(missing_ok=True)
    r.meta = {"store_key": key}
    return r


def _cfg(gamma_max, dgamma_in, th, eig):
    return aqs.AQSConfig(dgamma_in=dgamma_in, dgamma_th=th, gamma_max=gamma_max,
                         eig_expansion=eig, jacobian_g=True)


def coarse_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
               dgamma_in: float = 1e-4, eig: bool = False) -> aqs.AQSResult:
    """AQS from the start packing (record ``ch4_aqs`` of the store).

    Raises
    ------
    NotComputedError
        If the record is missing and ``THESIS_REPRO_NO_COMPUTE`` is set.
    """
    m = model_for(kind)
    cfg = _cfg(gamma_max, dgamma_in, dgamma_th, eig)
    name = f"aqs_{kind}_N{n}_s{seed}_g{gamma_max:g}_in{dgamma_in:g}_th{dgamma_th:g}_e{int(eig)}"
    par = dict(kind=kind, n=int(n), seed=int(seed), config=config_params(cfg),
               start=start_params(kind, n, seed))
    return _stored_run(RUN_UNIT, par, name, lambda: start_packing(kind, n, seed), m, cfg)


def branch_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float,
               coarse: aqs.AQSResult, dgamma_in: float = 1e-4, eig: bool = False):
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
    g0 = float(ev["scalars"][0])
    m = model_for(kind)
    cfg = _cfg(gamma_max, dgamma_in, dgamma_th, eig)
    name = (f"branch_{kind}_N{n}_s{seed}_at{g0:.6f}_g{gamma_max:g}_in{dgamma_in:g}"
            f"_th{dgamma_th:g}_e{int(eig)}")
    par = dict(kind=kind, n=int(n), seed=int(seed), config=config_params(cfg),
               start=start_params(kind, n, seed), branch_from=config_params(coarse.config),
               at=round(g0, 12))
    r = _stored_run(BRANCH_UNIT, par, name, lambda: aqs.unpack_state(ev, "minus_"), m, cfg)
    k = int(np.flatnonzero(np.isclose(coarse.records["gamma"], g0, rtol=0, atol=1e-12))[0])
    # the branch's first record is the gamma_c- state itself (without its previous-state fields)
    rec = {f: np.concatenate([coarse.records[f][:k + 1], r.records[f][1:]]) for f in r.records}
    return rec, r.events, r
