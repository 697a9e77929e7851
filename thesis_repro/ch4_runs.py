"""Cached AQS runs shared by the Chapter 4 / Appendix F–J chapters and validation.

Every run is an :func:`thesis_repro.aqs.run_aqs` call whose checkpoint file doubles as its cache:
``<results>/ch4/<name>.npz`` with ``<results>`` from env ``THESIS_REPRO_RESULTS`` (default
``./results``), written atomically.  A finished checkpoint is loaded instead of recomputed; an
unfinished one is resumed (same result bit for bit).

Branching: every run with the same start and Delta gamma_in is identical up to its first plastic
step at Delta gamma_in (the refinement only starts there).  Runs with a finer Delta gamma_Th are
therefore started from the gamma_c- state of the coarse run's first event (the state before the
plastic coarse step); the prefix of records is the coarse run's.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from . import aqs
from .model import ContactModel, thesis_harmonic
from .protocols import prepare

__all__ = ["results_dir", "QuickSpec", "quick_spec", "start_packing", "coarse_run",
           "branch_run", "model_for"]


def results_dir() -> str:
    """Directory for cached results (env THESIS_REPRO_RESULTS, default ./results)."""
    d = os.path.join(os.environ.get("THESIS_REPRO_RESULTS", "results"), "ch4")
    os.makedirs(d, exist_ok=True)
    return d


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


def start_packing(kind: str, n: int, seed: int):
    """FB packing at phi = 0.90 (prepare with increment 1e-2, intermediate tol 1e-10, FIRE)."""
    m = model_for(kind)
    path = os.path.join(results_dir(), f"start_{kind}_N{n}_s{seed}.npz")
    if os.path.exists(path):
        with np.load(path) as d:
            return aqs.unpack_state(d)
    p = prepare(n, [0.90], m, seed=seed, increment=1e-2, tol_intermediate=1e-10,
                relax_method="fire")[0.9]
    aqs._atomic_savez(path, **aqs.pack_state(p))
    return p


def _cfg(gamma_max, dgamma_in, th, eig):
    return aqs.AQSConfig(dgamma_in=dgamma_in, dgamma_th=th, gamma_max=gamma_max,
                         eig_expansion=eig, jacobian_g=True)


def coarse_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float = 1e-4,
               dgamma_in: float = 1e-4, eig: bool = False) -> aqs.AQSResult:
    """AQS from the start packing (cached)."""
    m = model_for(kind)
    name = f"aqs_{kind}_N{n}_s{seed}_g{gamma_max:g}_in{dgamma_in:g}_th{dgamma_th:g}_e{int(eig)}"
    ck = os.path.join(results_dir(), name + ".npz")
    return aqs.run_aqs(start_packing(kind, n, seed), m, _cfg(gamma_max, dgamma_in, dgamma_th,
                                                             eig), checkpoint=ck)


def branch_run(kind: str, n: int, seed: int, gamma_max: float, dgamma_th: float,
               coarse: aqs.AQSResult, dgamma_in: float = 1e-4, eig: bool = False):
    """Run with a finer Delta gamma_Th started at the coarse run's first gamma_c- state.

    Returns
    -------
    (records, events): records concatenated with the coarse prefix (identical by construction).
    """
    if not coarse.events:
        raise ValueError("the coarse run has no plastic event to branch from")
    ev = coarse.events[0]
    g0 = float(ev["scalars"][0])
    p0 = aqs.unpack_state(ev, "minus_")
    m = model_for(kind)
    name = (f"branch_{kind}_N{n}_s{seed}_at{g0:.6f}_g{gamma_max:g}_in{dgamma_in:g}"
            f"_th{dgamma_th:g}_e{int(eig)}")
    ck = os.path.join(results_dir(), name + ".npz")
    r = aqs.run_aqs(p0, m, _cfg(gamma_max, dgamma_in, dgamma_th, eig), checkpoint=ck)
    k = int(np.flatnonzero(np.isclose(coarse.records["gamma"], g0, rtol=0, atol=1e-12))[0])
    # the branch's first record is the gamma_c- state itself (without its previous-state fields)
    rec = {f: np.concatenate([coarse.records[f][:k + 1], r.records[f][1:]]) for f in r.records}
    return rec, r.events, r
