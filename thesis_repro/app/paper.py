"""The paper run's records: which ones the figures need, a redraw from them without computing,
and the provenance of a store (commit, machine, date, CPU time per unit and in total).

``thesis-repro figures --scale paper --results paper/results`` executes every chapter with
``THESIS_REPRO_NO_COMPUTE=1``.  This module gives the cheaper, chapter-independent checks that
CI runs against the committed records (``tests/test_paper_scale.py``):

* :func:`required` — the store records (unit, parameters) the Chapter 3 and Chapter 4 figures
  load, for the grids of :mod:`thesis_repro.studies.scales`;
* :func:`missing` — those of them absent from a store;
* :func:`redraw` — Figs 3.5 (D(omega)), 3.11 (G against k_T/k_N), D.1 (with and without
  rattlers), 4.1 (stress-strain of one sample), 4.9 (g averaged over the samples) and G.2
  (gamma_c against Delta gamma_Th, when the first sample has an event) drawn from the store
  alone (``THESIS_REPRO_NO_COMPUTE`` is set while it runs);
* :func:`store_provenance` / :func:`write_provenance` — commit, machine, date and per-unit CPU
  time of every record (``cpu_time_s`` of the sidecar; wall time where a record has no CPU time,
  flagged as such).

Command line::

    python -m thesis_repro.app.paper compute --results paper/results --workers 2   # the records
    python -m thesis_repro.app.paper provenance --results paper/results --out paper/provenance.json
    python -m thesis_repro.app.paper check --results paper/results        # lists missing records
    python -m thesis_repro.app.paper redraw --results paper/results --out paper/figures_check
    python -m thesis_repro.app.paper claims        # paper/claims.md: quick and paper verdicts
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
from pathlib import Path

import numpy as np

from thesis_repro.kernel import atomic
from thesis_repro.studies import scales
#: analysis options of the Chapter 3 chapter's samples (one definition, ch3_spectra's)
from thesis_repro.studies.ch3_spectra import CHAPTER_OPTS as CH3_OPTS


def grids(scale: str) -> dict:
    """The grids :func:`required` and :func:`redraw` use at ``scale``: ``ch3`` (main grid) and
    ``ch4`` (n, seeds, gamma_max, dgamma_in, dgamma_th).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the grids (:mod:`thesis_repro.studies.scales`).

    Returns
    -------
    dict
        ``{"ch3": {...}, "ch4": {...}}``; strains [dimensionless].
    """
    from thesis_repro.studies import ch3_spectra as ch3
    c4 = scales.ch4_params(scale)
    return {"ch3": scales.ch3_grid(scale, "main"), "ch3_blocks": ch3.analysis_blocks(scale),
            "ch4": dict(n=c4["n"], seeds=tuple(c4["seeds"]), gamma_max=c4["gamma_max"],
                        dgamma_in=c4["dgamma_in"], dgamma_th=c4["dgamma_th"],
                        criterion=c4["criterion"], th_list=tuple(c4["th_list"]),
                        appj_n=c4["appj_n"], appj_seeds=tuple(c4["appj_seeds"]))}


def _branch_params(g: dict, path: dict) -> list[tuple[str, dict]]:
    """(unit, params) of the App. G branch runs (Fig. G.2): every Delta gamma_Th of ``th_list``
    finer than the coarse run's, branched at its first event to gamma_c + 2e-4 (as
    ``chapters/appG`` and ``validation/test_ch4_aqs.py``), read off the first sample's path
    summary ``path`` (:func:`thesis_repro.studies.ch4_aqs.path_summaries`)."""
    from thesis_repro.studies import ch4_aqs as ch4_runs
    from thesis_repro.protocols.aqs import Event, config_params
    c4 = g["ch4"]
    ev = np.asarray(path["event_scalars"]).reshape(-1, 8)
    if not ev.shape[0]:
        return []
    g0 = Event(*map(float, ev[0])).gamma_minus
    run, _ = ch4_runs.run_params("harmonic", c4["n"], c4["seeds"][0], c4["gamma_max"],
                                 c4["dgamma_th"], c4["dgamma_in"],
                                 criterion=c4.get("criterion", "thesis"))
    out = []
    for th in _branch_ths(c4):
        cfg = ch4_runs._cfg(g0 + 2e-4, c4["dgamma_in"], th, False)
        out.append((ch4_runs.BRANCH_UNIT, dict(
            kind="harmonic", n=int(c4["n"]), seed=int(c4["seeds"][0]), config=config_params(cfg),
            start=ch4_runs.start_params("harmonic", c4["n"], c4["seeds"][0]),
            branch_from=run["config"], at=round(g0, 12))))
    return out


#: the figures :func:`redraw` draws
FIGURES = ("fig_3_5", "fig_3_11", "fig_D_1", "fig_4_1", "fig_4_2", "fig_4_9", "fig_G_2")


def shipped_figures(root):
    """The figures a shipped store promises (``manifest.json`` beside the store folder).

    A paper run is shipped as it finishes, chapter by chapter: ``paper/manifest.json`` lists
    the figures of :data:`FIGURES` whose records ``paper/results`` holds (and what ran), and
    :func:`missing` / :func:`redraw` check exactly those.

    Parameters
    ----------
    root : str or Path
        Folder of the store.

    Returns
    -------
    tuple of str or None
        The figures listed, or None without a manifest (then every figure is expected).
    """
    path = Path(root).parent / "manifest.json"
    if not path.exists():
        return None
    return _figures(json.loads(path.read_text())["figures"])


def _figures(figures) -> tuple:
    if figures is None:
        return FIGURES
    bad = [f for f in figures if f not in FIGURES]
    if bad:
        raise ValueError(f"figures must be among {FIGURES}, got {bad}")
    return tuple(figures)


def _blocks(g: dict) -> list[dict]:
    """The Chapter 3 analysis blocks of ``g`` (one block of :data:`CH3_OPTS` on the whole grid
    when ``g`` names none, as grids built before the blocks)."""
    c3 = g["ch3"]
    return g.get("ch3_blocks") or [dict(name="all", phis=tuple(c3["phis"]),
                                        kts=(0.0,) + tuple(c3["kts"]), opts=dict(CH3_OPTS))]


def _ch3_samples(g: dict) -> dict:
    """Every Chapter 3 record of ``g``'s blocks, merged per (phi, k_T/k_N, seed)."""
    from thesis_repro.studies import ch3_spectra as ch3
    c3 = g["ch3"]
    return ch3.run_blocks(c3["n"], c3["phis"], c3["seeds"], _blocks(g),
                          increment=c3["increment"], tol_intermediate=c3["tol_intermediate"])


def _branch_ths(c4: dict) -> list:
    """The Delta gamma_Th of App. G's branches: those of ``th_list`` finer than the coarse
    run's."""
    return [th for th in c4.get("th_list", ()) if th < c4["dgamma_th"]]


def required(g: dict, root=None, figures=None) -> list[tuple[str, dict]]:
    """(unit, params) of every record the redrawn figures read, for grids ``g`` (:func:`grids`).

    Chapter 4's samples are read as their path summaries (``ch4_path``); the first sample's
    full run only for Fig. G.2, whose App. G branch runs are keyed by that run's first event,
    so they are listed only when ``root`` (a store) holds it.

    Parameters
    ----------
    g : dict
        Grids of :func:`grids`.
    root : str or Path, optional
        Folder of the store.
    figures : sequence of str, optional
        The figures of :data:`FIGURES` to redraw (default all).

    Returns
    -------
    list of (str, dict)
    """
    from thesis_repro.studies import ch3_spectra as ch3, ch4_aqs as ch4_runs
    figs = _figures(figures)
    ch3_needed = bool(set(figs) & {"fig_3_5", "fig_3_11", "fig_D_1"})
    c3, c4 = g["ch3"], g["ch4"]
    phis = tuple(sorted(float(p) for p in c3["phis"]))
    out = [(ch3.SAMPLE_UNIT, ch3.sample_params(c3["n"], phi, float(kt), seed, b["opts"],
                                               c3["increment"], c3["tol_intermediate"], phis))
           for b in _blocks(g) for phi in b["phis"] for kt in b["kts"] for seed in c3["seeds"]]
    for seed in c4["seeds"]:
        par, _ = ch4_runs.run_params("harmonic", c4["n"], seed, c4["gamma_max"],
                                     c4["dgamma_th"], c4["dgamma_in"],
                                     criterion=c4.get("criterion", "thesis"))
        out.append((ch4_runs.PATH_UNIT, dict(run=par, fields=list(ch4_runs.PATH_FIELDS))))
    if root is not None and "fig_G_2" in figs:
        from thesis_repro.store.records import Store
        rec = Store(root).load(*[u for u in out if u[0] == ch4_runs.PATH_UNIT][0])
        if rec is not None:
            out += _branch_params(g, rec.arrays)
    if root is not None and "fig_4_2" in figs:
        out += _fine_branch_required(root)
    return [(u, p) for u, p in out if u != ch3.SAMPLE_UNIT or ch3_needed]


def _fine_branch_required(root) -> list[tuple[str, dict]]:
    """(unit, params) of Fig. 4.2's branch summaries (paper scale) in the store at ``root``:
    the thesis criterion's, and the "rearrangement" one where the thesis's stalled; named
    only as far as the store lets them be keyed (the first event of the coarse summary)."""
    from thesis_repro.studies import ch4_aqs as ch4_runs
    from thesis_repro.store.records import NotComputedError, Store
    st = Store(root, compute=False)
    try:
        return [(ch4_runs.PATH_UNIT, par) for par in
                ch4_runs.fine_branch_params("paper", store=st)]
    except NotComputedError:
        return []


def missing(root, g: dict, figures=None) -> list[str]:
    """Records of :func:`required` not (validly) in the store at ``root``, one line each.

    Parameters
    ----------
    root : str or Path
        Folder of the store.
    g : dict
        Grids of :func:`grids`.
    figures : sequence of str, optional
        The figures of :data:`FIGURES` to redraw (default all).

    Returns
    -------
    list of str
    """
    from thesis_repro.store.records import Store
    st = Store(root)
    return [f"{unit} {json.dumps(par, sort_keys=True, default=str)}"
            for unit, par in required(g, root, figures) if not st.has(unit, par)]


def _env(**kv):
    """The settings ``kv`` for a block (:func:`thesis_repro.store.settings.overriding`)."""
    from thesis_repro.store.settings import overriding
    return overriding(**kv)


def redraw(root, g: dict, out, scale: str, figures=None) -> dict:
    """Draw Figs 3.5, 3.11, D.1, 4.1, 4.9 and G.2 from the store at ``root`` without computing.

    Parameters
    ----------
    root : str or Path
        Folder of the store.
    g : dict
        Grids of :func:`grids`.
    out : str or Path
        Figure folder.
    scale : {"quick", "paper"}
        Scale recorded in the figure metadata.
    figures : sequence of str, optional
        The figures of :data:`FIGURES` to draw (default all).

    Returns
    -------
    dict
        ``{figure: {png, pdf, csv paths}}``.

    Raises
    ------
    NotComputedError
        If a record is missing (computing is switched off while this runs).
    """
    figs = _figures(figures)
    done = {}
    with _env(THESIS_REPRO_RESULTS=root, THESIS_REPRO_NO_COMPUTE="1"):
        if set(figs) & {"fig_3_5", "fig_3_11", "fig_D_1"}:
            done.update(_redraw_ch3(g, out, scale, figs))
        if set(figs) & {"fig_4_1", "fig_4_2", "fig_4_9", "fig_G_2"}:
            done.update(_redraw_ch4(g, out, scale, figs))
    return done


def _redraw_ch3(g, out, scale, figs):
    """Figs 3.5, 3.11 and D.1 of :func:`redraw` (those of ``figs``)."""
    from thesis_repro.studies import ch3_spectra as ch3
    from thesis_repro.app.figures import new_figure, save_figure
    c3 = g["ch3"]
    done = {}
    S = _ch3_samples(g)
    phi = max(float(p) for p in c3["phis"])
    meta3 = dict(N=c3["n"], samples=len(c3["seeds"]), scale=scale, phi=phi,
                 source="thesis_repro.app.paper.redraw (store records only)")
    fig, ax = new_figure()
    cols = {}
    for kt in c3["kts"]:
        c, D = ch3.dos(S, phi, kt)
        ax.loglog(c[D > 0], D[D > 0], "o-", ms=3, label=f"k_T/k_N = {kt:g}")
        cols["omega"], cols[f"D_{kt:g}"] = c, D
    ax.set_xlabel("omega t0"); ax.set_ylabel("D(omega) / t0"); ax.legend()
    done["fig_3_5"] = save_figure(fig, "fig_3_5", cols, meta3, outdir=out)
    fig, ax = new_figure()
    cols = {"kt": np.array((0.0,) + tuple(c3["kts"]))}
    for ph in c3["phis"]:
        # the mean over the samples whose packing is jammed (an unjammed one has no G)
        vals = [ch3.per_seed(S, ph, float(kt), "G_direct") for kt in cols["kt"]]
        G = np.array([v.mean() if v.size else np.nan for v in vals])
        nj = min(v.size for v in vals)
        if nj:
            ax.semilogx(np.where(cols["kt"] > 0, cols["kt"], min(c3["kts"]) / 10), G, "o-",
                        ms=3, label=f"phi = {ph} ({nj} of {len(c3['seeds'])} jammed)")
        cols[f"G_phi{ph}"] = G
        cols[f"jammed_phi{ph}"] = np.array([v.size for v in vals], float)
    ax.set_xlabel("k_T/k_N (k_T = 0 drawn at the left)"); ax.set_ylabel("G [G*]")
    ax.legend()
    done["fig_3_11"] = save_figure(fig, "fig_3_11", cols, dict(meta3, phi=list(c3["phis"])),
                                   outdir=out)
    fig, ax = new_figure()
    kt = min(c3["kts"])
    c, D = ch3.dos(S, phi, kt)
    _, Dn = ch3.dos(S, phi, kt, prefix="nr_")
    ax.loglog(c[D > 0], D[D > 0], "o", label="all modes")
    ax.loglog(c[Dn > 0], Dn[Dn > 0], "^", label="rattlers removed (Z_Th = 2)")
    ax.set_xlabel("omega t0"); ax.set_ylabel("D(omega) / t0"); ax.legend()
    done["fig_D_1"] = save_figure(fig, "fig_D_1", dict(omega=c, D=D, D_no_rattlers=Dn),
                                  dict(meta3, kt=kt), outdir=out)
    return {f: v for f, v in done.items() if f in figs}


def _redraw_ch4(g, out, scale, figs):
    """Figs 4.1, 4.9 and G.2 of :func:`redraw` (those of ``figs``): the samples' paths from
    their summaries, Fig. G.2 from the first sample's full run and its branches."""
    from thesis_repro.studies import ch4_aqs as ch4_runs
    from thesis_repro.protocols.aqs import Event
    from thesis_repro.app.figures import new_figure, save_figure
    c4 = g["ch4"]
    done = {}
    crit = c4.get("criterion", "thesis")
    R = ch4_runs.path_summaries("harmonic", c4["n"], c4["seeds"], c4["gamma_max"],
                                c4["dgamma_th"], c4["dgamma_in"], criterion=crit, workers=1)
    meta4 = dict(N=c4["n"], scale=scale, phi=0.90, kt=1.0, plastic_criterion=crit,
                 source="thesis_repro.app.paper.redraw (store records only)")
    r0 = R[c4["seeds"][0]]
    fig, ax = new_figure()
    ax.plot(r0["gamma"], r0["sigma"], "o", ms=2, label="simulation")
    ax.plot(r0["gamma"], r0["sigma_th"], "-", lw=0.8, label="theory (Eq. 4.51)")
    ax.set_xlabel("gamma"); ax.set_ylabel("sigma [k_N]"); ax.legend()
    done["fig_4_1"] = save_figure(fig, "fig_4_1", dict(gamma=r0["gamma"], sigma=r0["sigma"],
                                                       sigma_th=r0["sigma_th"]),
                                  dict(meta4, samples=1, seed=c4["seeds"][0]), outdir=out)
    if "fig_4_2" in figs:
        B = ch4_runs.fine_branch_summaries(scale)
        fig, ax = new_figure()
        ax.plot(r0["gamma"], r0["sigma"], "o", ms=2, label="Delta gamma_Th = 1e-4")
        th = B["thesis"]
        cols = dict(gamma=r0["gamma"], sigma=r0["sigma"], gamma_fine=th["gamma"],
                    sigma_fine=th["sigma"])
        m42 = dict(meta4, samples=1, seed=c4["seeds"][0])
        if "rearrangement" in B:
            rr = B["rearrangement"]
            ax.plot(rr["gamma"], rr["sigma"], "x", ms=2, color="tab:green",
                    label="Delta gamma_Th = 1e-8, opt-in 'rearrangement' criterion")
            ax.axvline(float(th["stalled_at"]), color="gray", lw=0.5, ls="--")
            cols.update(gamma_rearrangement=rr["gamma"], sigma_rearrangement=rr["sigma"])
            m42["thesis_criterion_stalled_at"] = float(th["stalled_at"])
        # drawn last: where the two 1e-8 branches coincide the thesis's one stays visible
        ax.plot(th["gamma"], th["sigma"], "^", ms=1.5, color="tab:orange",
                label="Delta gamma_Th = 1e-8" + (" (thesis criterion; stalls at the dashed "
                                                 "line)" if "rearrangement" in B else ""))
        ax.set_xlabel("gamma"); ax.set_ylabel("sigma [k_N]"); ax.legend(fontsize=6)
        done["fig_4_2"] = save_figure(fig, "fig_4_2", cols, m42, outdir=out)
    A = ch4_runs.sample_average(R, c4["gamma_max"], c4["dgamma_in"])
    grid, ms, ss, mt = A["gamma"], A["g_sim_mean"], A["g_sim_sd"], A["g_th_mean"]
    fig, ax = new_figure()
    ax.errorbar(grid, ms, yerr=ss, fmt=".", ms=2, lw=0.3, label="simulation (mean +- sd)")
    ax.plot(grid, mt, "-", lw=0.8, label="theory (Hessian), steps without an event")
    ax.set_xlabel("gamma"); ax.set_ylabel("G [k_N]"); ax.legend()
    done["fig_4_9"] = save_figure(fig, "fig_4_9", dict(gamma=grid, g_sim_mean=ms,
                                                       g_sim_sd=ss, g_th_mean=mt),
                                  dict(meta4, samples=len(R)), outdir=out)
    # Fig. G.2: gamma_c of the first sample's first event against Delta gamma_Th
    s0 = c4["seeds"][0]
    ev = np.asarray(R[s0]["event_scalars"]).reshape(-1, 8)
    if "fig_G_2" in figs and ev.shape[0]:
        from thesis_repro.store.records import NotComputedError, Store
        st = Store()                        # the store of redraw's settings
        ths, gcs = [c4["dgamma_th"]], [Event(*map(float, ev[0])).gamma_plus]
        for (unit, par), th in zip(_branch_params(g, R[s0]), _branch_ths(c4)):
            rec = st.load(unit, par)
            if rec is None:
                raise NotComputedError(f"{unit} seed={s0} Delta gamma_Th={th:g} is not in "
                                       f"{st.root}")
            evs = ch4_runs.result_from_record(rec).events
            ths.append(th)
            gcs.append(Event.of(evs[0]).gamma_plus if evs else np.nan)
        fig, ax = new_figure()
        ax.semilogx(ths, gcs, "o-")
        ax.set_xlabel("Delta gamma_Th"); ax.set_ylabel("gamma_c")
        done["fig_G_2"] = save_figure(fig, "fig_G_2", dict(dgamma_th=np.array(ths),
                                                           gamma_c=np.array(gcs)),
                                      dict(meta4, samples=1, seed=s0), outdir=out)
    return {f: v for f, v in done.items() if f in figs}


# --- computing the shipped part --------------------------------------------------------------------

#: what :func:`compute` runs, in this order
PARTS = ("ch3", "ch3_small", "ch4", "maps", "appG", "appJ")


def compute(root, parts=PARTS, *, workers: int | None = None, scheduler: str | None = None,
            progress: bool = False) -> None:
    """Compute the records of the paper scale's redrawn figures into the store at ``root``.

    ``ch3``: the ten N = 1024 compression paths, the analysis blocks of
    :func:`thesis_repro.studies.ch3_spectra.analysis_blocks` and the modes of Fig. 3.3;
    ``ch3_small``: the five N = 128 paths and the blocks of
    :func:`thesis_repro.studies.ch3_spectra.small_blocks` (Figs 3.2, 3.9, 3.10);
    ``ch4``: the 30 coarse AQS runs
    of Chapter 4 and their path summaries; ``maps``: the N = 1024 run of Figs 4.4-4.6 to its
    first event, the event's 1e-8 branch and the strained state (:func:`thesis_repro.studies.
    ch4_aqs.maps_event`); ``appG``: App. G's branch runs of the first sample (Fig. G.2);
    ``appJ``: App. J's G0 tables of the five samples (Fig. J.1).  Every unit is a record as soon
    as it finishes, so a killed run resumes where it stopped (an AQS run from its checkpoint).

    Parameters
    ----------
    root : str or Path
        Folder of the store.
    parts : sequence of str
        Which of :data:`PARTS` to run.
    workers : int, optional
        Worker processes of the sweeps.
    scheduler : str, optional
        Dask scheduler address.
    progress : bool
        Show progress bars.
    """
    from thesis_repro.studies import ch3_spectra as ch3, ch4_aqs as ch4_runs
    from thesis_repro.store.records import Store
    from thesis_repro.protocols.aqs import Event
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise ValueError(f"parts must be among {PARTS}, got {bad}")
    st = Store(root)
    g = grids("paper")
    c4 = g["ch4"]
    if "ch3" in parts:
        ch3.block_samples("paper", progress=progress, workers=workers, scheduler=scheduler,
                          store=st)
        with _env(THESIS_REPRO_RESULTS=str(root)):
            ch3.fig33_modes("paper")
    if "ch3_small" in parts:
        ch3.block_samples("paper", "small", progress=progress, workers=workers,
                          scheduler=scheduler, store=st)
    if "ch4" in parts:
        ch4_runs.path_summaries("harmonic", c4["n"], c4["seeds"], c4["gamma_max"],
                                c4["dgamma_th"], c4["dgamma_in"], criterion=c4["criterion"],
                                store=st, workers=workers, scheduler=scheduler)
    if "maps" in parts:
        with _env(THESIS_REPRO_RESULTS=str(root)):
            mspec, evs = ch4_runs.maps_event("paper")
            ch4_runs.first_event_fields(mspec, evs)
    if "appJ" in parts:
        from thesis_repro.studies.appJ_g0 import g0_table
        for s in c4["appj_seeds"]:
            g0_table(c4["appj_n"], s, store=st)
    if "appG" in parts:
        s0 = c4["seeds"][0]
        coarse = ch4_runs.coarse_runs("harmonic", c4["n"], [s0], c4["gamma_max"],
                                      c4["dgamma_th"], c4["dgamma_in"],
                                      criterion=c4["criterion"], store=st, workers=1)[s0]
        if coarse.events:
            g0 = Event.of(coarse.events[0]).gamma_minus
            for th in _branch_ths(c4):
                ch4_runs.branch_run("harmonic", c4["n"], s0, g0 + 2e-4, th, coarse,
                                    c4["dgamma_in"], criterion=c4["criterion"], store=st)


# --- provenance ----------------------------------------------------------------------------------

def _machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for ln in fh:
                if ln.startswith("model name"):
                    cpu = ln.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = None
    try:
        with open("/proc/meminfo") as fh:
            for ln in fh:
                if ln.startswith("MemTotal"):
                    mem = round(int(ln.split()[1]) / 2 ** 20, 1)
                    break
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {"host": platform.node(), "cpu": cpu, "cpus": os.cpu_count(), "memory_GiB": mem,
            "system": platform.platform(), "load_average": load}


def store_provenance(root) -> dict:
    """Provenance of every record of the store at ``root``.

    Parameters
    ----------
    root : str or Path
        Folder of the store.

    Returns
    -------
    dict
        ``commit`` (of this checkout), ``machine``, ``date`` (UTC), ``units``: per unit name the
        record count, ``cpu_s`` (sum of recorded CPU times), ``wall_s`` (sum of wall times),
        ``without_cpu`` (records with only a wall time, e.g. written before CPU times were
        recorded, or adopted), ``cpu_in_source_s`` (CPU of summaries whose run is in the store
        too, counted there and left out here), ``commits`` and ``hosts`` that wrote them, first / last creation
        date; ``records``: one line per record (unit, key, seed, cpu_s, wall_s, created,
        git_commit, host; ``counted`` False for a summary whose run is in the store);
        ``total``: the same sums over all units.
    """
    from thesis_repro.store.records import Store, _git_commit, unit_key
    st = Store(root)
    units, rows = {}, []
    derived = []            # (unit, cpu, source "unit/key") of summaries that carry a run's CPU
    for name in st.names():
        u = dict(records=0, cpu_s=0.0, wall_s=0.0, without_cpu=0, commits=[], hosts=[],
                 first=None, last=None)
        for key in st.keys(name):
            p = Path(st.root) / name / f"{key}.json"
            try:
                meta = json.loads(p.read_text())
            except (OSError, ValueError):
                continue
            cpu = meta.get("cpu_time_s")
            if cpu is None:
                cpu = (meta.get("status") or {}).get("cpu_time_s")
            wall = meta.get("wall_time_s")
            src = (meta.get("scalars") or {}).get("derived_from")
            if not src and isinstance((meta.get("params") or {}).get("run"), dict):
                # a sample's path summary (ch4_aqs.path_summaries) names its run by parameters
                src = f"ch4_aqs/{unit_key('ch4_aqs', meta['params']['run'])}"
            if src and cpu is not None:
                derived.append((name, key, float(cpu), src))
            u["records"] += 1
            if cpu is not None:
                u["cpu_s"] += float(cpu)
            else:
                u["without_cpu"] += 1
            if wall is not None:
                u["wall_s"] += float(wall)
            for k, lst in (("git_commit", "commits"), ("host", "hosts")):
                if meta.get(k) and meta[k] not in u[lst]:
                    u[lst].append(meta[k])
            c = meta.get("created")
            if c:
                u["first"] = c if u["first"] is None else min(u["first"], c)
                u["last"] = c if u["last"] is None else max(u["last"], c)
            rows.append(dict(unit=name, key=key, seed=meta.get("seed"), cpu_s=cpu, wall_s=wall,
                             created=c, git_commit=meta.get("git_commit"), host=meta.get("host")))
        units[name] = u
    # a summary whose run is in the store too: its CPU is that run's, counted once (in the run)
    for name, key, cpu, src in derived:
        unit, _, skey = src.partition("/")
        if (Path(st.root) / unit / f"{skey}.json").exists():
            units[name]["cpu_s"] -= cpu
            units[name]["cpu_in_source_s"] = units[name].get("cpu_in_source_s", 0.0) + cpu
            next(r for r in rows if r["unit"] == name and r["key"] == key)["counted"] = False
    total = dict(records=sum(u["records"] for u in units.values()),
                 cpu_s=sum(u["cpu_s"] for u in units.values()),
                 wall_s=sum(u["wall_s"] for u in units.values()),
                 without_cpu=sum(u["without_cpu"] for u in units.values()))
    return {"commit": _git_commit(), "machine": _machine(),
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "store": str(Path(root)), "units": units, "total": total, "records": rows}


def provenance_markdown(prov: dict) -> str:
    """A short Markdown table of :func:`store_provenance` (per unit and total).

    Parameters
    ----------
    prov : dict
        From :func:`store_provenance`.

    Returns
    -------
    str
    """
    m = prov["machine"]
    lines = [f"Commit `{prov['commit']}` · {m['host']} ({m['cpu']}, {m['cpus']} CPUs, "
             f"{m['memory_GiB']} GiB) · {prov['date']}", "",
             "| Unit | Records | CPU [s] | Wall [s] | Records without CPU time |",
             "|---|---|---|---|---|"]
    for name, u in prov["units"].items():
        lines.append(f"| {name} | {u['records']} | {u['cpu_s']:.1f} | {u['wall_s']:.1f} | "
                     f"{u['without_cpu']} |")
    t = prov["total"]
    lines.append(f"| **total** | {t['records']} | {t['cpu_s']:.1f} ({t['cpu_s'] / 3600:.2f} h) | "
                 f"{t['wall_s']:.1f} | {t['without_cpu']} |")
    return "\n".join(lines) + "\n"


def write_provenance(root, out) -> Path:
    """Write :func:`store_provenance` of ``root`` as JSON to ``out`` (atomic), its per-record
    lines as CSV (``.csv``, a third of their JSON size) and the Markdown table (``.md``) beside
    it.

    Parameters
    ----------
    root : str or Path
        Folder of the store.
    out : str or Path
        JSON file to write.

    Returns
    -------
    Path
        The JSON file (without ``records``: they are the CSV).
    """
    prov = store_provenance(root)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cols = ("unit", "key", "seed", "cpu_s", "wall_s", "counted", "created", "git_commit",
            "host")
    lines = [",".join(cols)] + [",".join("" if r.get(c) is None else str(r.get(c)).replace(",", ";")
                                         for c in cols) for r in prov["records"]]
    head = {k: v for k, v in prov.items() if k != "records"}
    for path, text in ((out, json.dumps(head, indent=1, sort_keys=True)),
                       (out.with_suffix(".csv"), "\n".join(lines) + "\n"),
                       (out.with_suffix(".md"), provenance_markdown(prov))):
        atomic.write_text(path, text)
    return out


# --- the claims at both scales -------------------------------------------------------------------

#: the paragraph above the table of ``claims``
CLAIMS_PREAMBLE = (
    "Each claim of SPEC §5 with the thesis's statement or number, the verdict and headline of "
    "the quick-scale validation (N = 128, 3 samples; `paper/validation/quick_summary.json`) and "
    "of the paper-scale validation (N = 1024 x 10 and N = 128 x 5 or 30, from `paper/results`; "
    "`paper/validation/paper_summary.json`, report in `paper/report.md`).  Written by "
    "`python -m thesis_repro.app.paper claims`.\n\n")


def claims_side_by_side(quick: dict | None, paper: dict | None) -> str:
    """A Markdown table of the 22 claims: the thesis's statement and number, then the verdict,
    headline and scale of the quick and the paper validation side by side.

    Parameters
    ----------
    quick, paper : dict or None
        Validation summaries (:func:`thesis_repro.app.report.build_summary`) of the two
        scales; a claim absent from one (or a summary that is None) reads "not run".

    Returns
    -------
    str
        The table, one row per claim of :data:`thesis_repro.app.report.CLAIMS`.
    """
    from thesis_repro.app.report import CLAIMS, claim_headline, _md_cell

    def cell(summary, cid):
        e = ((summary or {}).get("claims") or {}).get(cid)
        if not e or not e.get("records"):
            return "not run", "", ""
        ours, _, sc = claim_headline(e)
        return e.get("verdict", "not run"), ours, sc

    rows = ["| Claim | Thesis | Quick: verdict | Quick: measured (scale) | Paper: verdict | "
            "Paper: measured (scale) |", "|---|---|---|---|---|---|"]
    for cid in CLAIMS:
        th = ""
        for s in (paper, quick):
            e = ((s or {}).get("claims") or {}).get(cid) or {}
            _, t, _ = claim_headline(e)
            th = th or t
        qv, qh, qs = cell(quick, cid)
        pv, ph, ps = cell(paper, cid)
        rows.append("| " + " | ".join(_md_cell(x) for x in (
            f"{cid} ({CLAIMS[cid][0]})", th or CLAIMS[cid][1], qv, f"{qh} ({qs})" if qs else qh, pv,
            f"{ph} ({ps})" if ps else ph)) + " |")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    """``python -m thesis_repro.app.paper compute|provenance|check|redraw|claims`` (module
    docstring).

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0, or 1 when ``check`` finds missing records.
    """
    import argparse
    ap = argparse.ArgumentParser(prog="python -m thesis_repro.app.paper")
    ap.add_argument("verb", choices=("compute", "provenance", "check", "redraw", "claims"))
    ap.add_argument("--results", default="paper/results")
    ap.add_argument("--scale", choices=scales.SCALES, default="paper")
    ap.add_argument("--out", default=None)
    ap.add_argument("--parts", default=None, help=f"compute: comma-separated of {PARTS}")
    ap.add_argument("--workers", type=int, default=None, help="compute: worker processes")
    ap.add_argument("--scheduler", default=None, help="compute: Dask scheduler address")
    ap.add_argument("--figures", default=None,
                    help="comma-separated figures (default: the store's manifest, else all)")
    ap.add_argument("--quick", default="paper/validation/quick_summary.json",
                    help="claims: the quick-scale validation summary")
    ap.add_argument("--paper", default="paper/validation/paper_summary.json",
                    help="claims: the paper-scale validation summary")
    a = ap.parse_args(argv)
    if a.verb == "claims":
        summ = [json.loads(Path(f).read_text()) if Path(f).exists() else None
                for f in (a.quick, a.paper)]
        text = ("# The claims at both scales\n\n" + CLAIMS_PREAMBLE
                + claims_side_by_side(*summ))
        atomic.write_text(a.out or "paper/claims.md", text)
        print(a.out or "paper/claims.md")
        return 0
    ap_parts = a.parts.split(",") if a.parts else list(PARTS)
    figs = (a.figures.split(",") if a.figures else shipped_figures(a.results))
    if a.verb == "compute":
        compute(a.results, ap_parts, workers=a.workers, scheduler=a.scheduler, progress=True)
        return 0
    if a.verb == "provenance":
        print(write_provenance(a.results, a.out or "paper/provenance.json"))
        return 0
    if a.verb == "check":
        miss = missing(a.results, grids(a.scale), figs)
        print("\n".join(miss) if miss else "all records present")
        return 1 if miss else 0
    for f, p in redraw(a.results, grids(a.scale), a.out or "paper/figures_check", a.scale,
                       figs).items():
        print(f, p["png"])
    return 0


__all__ = ["CH3_OPTS", "FIGURES", "PARTS", "compute", "shipped_figures", "grids", "required", "missing", "redraw", "store_provenance",
           "provenance_markdown", "write_provenance", "claims_side_by_side", "CLAIMS_PREAMBLE"]


if __name__ == "__main__":
    raise SystemExit(main())
