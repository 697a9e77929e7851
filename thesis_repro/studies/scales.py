"""The two scales of a run, written down once: ``quick`` (CI, minutes) and ``paper`` (the thesis).

Every size, sample count, parameter grid, strain step and threshold that a chapter runs at the
paper scale is read from the thesis's figure captions and text and kept here, in one table:

* :data:`CH3` — the Chapter 3 grids (Hertz, k_T/k_N scan, phi 0.83-0.90);
* :data:`CH4` — the Chapter 4 / App. F-J AQS study (harmonic, k_T/k_N = 1, phi = 0.90);
* :data:`FIGURES` — one row per thesis figure: which grid it uses, its N, samples, phi and
  k_T/k_N values, strain steps and thresholds, and the caption or sentence that states them.

:func:`thesis_repro.studies.ch3_spectra.parameters` and :func:`thesis_repro.studies.ch4_aqs.quick_spec` return rows of
:data:`CH3` / :data:`CH4`; ``docs/paper-scale.md`` is :func:`markdown` (a test keeps the two
equal).  The quick scale keeps the same structure at N <= 128 and a few samples.

Thesis sources (line numbers of ``thesis.txt`` are not cited; captions and sections are):

* Sec. 3.3 (parameters): "we mainly present the results for N = 1024 and Delta gamma = 1e-6 with
  the ensemble averages of 10 samples for each k_T/k_N and phi. Some results are obtained with
  N = 128, Delta gamma = 1e-6, and five samples"; "k_T/k_N ... 0.0 to 10.0 and phi ... 0.83 to
  0.90"; F_Th = 1e-14 k_N d^{3/2}; Delta t = 1e-2 t0.
* Sec. 2.3.1: "We adopt Phi = 1e-4 throughout this thesis" (compression increment).
* Sec. 4.5 (simulation): "k_T/k_N = 1, phi = 0.90, and Delta gamma_in = 1e-4 with the ensemble
  averages of 30 samples, except for Appendix J.2"; F_Th = 1e-14 k_N d.
* App. G: Delta gamma_in = 1e-4, backtracking by factors 10 "until we reach Delta gamma <
  Delta gamma_Th ... the smallest value of Delta gamma_Th is 1e-10".
* App. J.2: "we take the average over 5 ensembles for each phi and k_T".
"""
from __future__ import annotations

import math

import numpy as np

SCALES = ("quick", "paper")

#: force-balance threshold F_Th [k_N d^{3/2} (Hertz) / k_N d (harmonic)] (Sec. 3.3, Sec. 4.5)
from thesis_repro.kernel.integrate import F_TH  # noqa: E402


def log_grid(start: float, stop: float, num: int) -> np.ndarray:
    """``num`` log-spaced values from ``start`` to ``stop`` (both included), the same on every CPU.

    The values of ``np.geomspace`` depend on the CPU: numpy computes the powers with its
    AVX-512 routines where the CPU has them and with the C library's ``pow`` elsewhere, and the
    two differ in the last bit for some exponents.  A grid that enters a store key must be the
    same everywhere, so here every power is the C library's (``math.log10`` and Python's
    ``**``) on numpy's linspace of the exponents; the values are those of ``np.geomspace`` on a
    CPU without AVX-512.

    Parameters
    ----------
    start, stop : float
        First and last value, > 0 [any unit].
    num : int
        Number of values, >= 1 (one value: ``start``).

    Returns
    -------
    ndarray of float, shape (num,).
    """
    if not (start > 0 and stop > 0 and int(num) >= 1):
        raise ValueError(f"need start > 0, stop > 0 and num >= 1, got {start}, {stop}, {num}")
    exps = np.linspace(math.log10(start), math.log10(stop), int(num))
    out = np.array([10.0 ** float(e) for e in exps])
    out[0] = start
    if out.size > 1:
        out[-1] = stop
    return out


#: Chapter 3 grids.  ``main``: the N = 1024 x 10 samples grid of Figs 3.3-3.8, 3.11-3.13, D.1,
#: D.2 (quick: N = 128 x 3); ``small``: the N = 128 x 5 samples grid of Figs 3.2, 3.9, 3.10
#: (quick: the quick main grid).  ``increment`` is the compression increment Phi;
#: ``tol_intermediate`` the residual to which intermediate increments are relaxed (None: F_Th,
#: as the thesis); ``dgamma`` the step strain of the simulated G (Eq. 3.18).
CH3 = {
    "quick": {
        "main": dict(n=128, phis=(0.86, 0.90), kts=(1e-8, 1e-4, 1e-2, 1.0, 2.0, 10.0),
                     seeds=(1, 2, 3), increment=1e-2, tol_intermediate=1e-10, dgamma=1e-6),
        "small": dict(n=128, phis=(0.86, 0.90), kts=(1e-8, 1e-4, 1e-2, 1.0, 2.0, 10.0),
                      seeds=(1, 2, 3), increment=1e-2, tol_intermediate=1e-10, dgamma=1e-6),
    },
    "paper": {
        "main": dict(n=1024, phis=(0.83, 0.84, 0.85, 0.86, 0.87, 0.88, 0.89, 0.90),
                     kts=(1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0, 2.0, 10.0),
                     seeds=tuple(range(1, 11)), increment=1e-4, tol_intermediate=None,
                     dgamma=1e-6),
        "small": dict(n=128, phis=(0.83, 0.84, 0.85, 0.86, 0.87, 0.88, 0.89, 0.90),
                      kts=(1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0, 2.0, 10.0),
                      seeds=tuple(range(1, 6)), increment=1e-4, tol_intermediate=None,
                      dgamma=1e-6),
    },
}

#: k_T/k_N of the fine G_NA scan around its sign change (Fig. 3.12, claim C9), both scales
CH3_SCAN_KTS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0)

#: Chapter 4 / App. F-J study.  ``seeds``: samples of Figs 4.1 and 4.9 (the thesis averages 30);
#: ``seed``: the one sample of Figs 4.2-4.8, F.1, G.1-G.3; ``th_list``: the Delta gamma_Th of
#: App. G's refinement; ``fine_th``: Fig. 4.2's Delta gamma_Th; ``fine_stall_trials``: its
#: stall cap (AQSConfig.stall_trials: 5,000 trials without the strain advancing by
#: Delta gamma_in, against a few tens for a resolved event); ``maps_n``: N of Figs 4.4-4.6,
#: ``maps_gamma_max``: the strain cap of the N = maps_n run of those figures, which stops at its
#: first event (only where maps_n differs from n, else they take the sample's 1e-8 branch);
#: ``hertz_*``: the frictionless Hertz control of App. G; ``err_gamma_max``: App. F's run
#: (no projection); ``appj_n, appj_seeds``: App. J.2's G0 table; ``criterion``: the plastic
#: criterion of the sample runs (:attr:`thesis_repro.protocols.aqs.AQSConfig.plastic_criterion`; "thesis"
#: is the thesis's; on a branch of negative rigidity it flags every step and the run does not
#: reach gamma = 0.5 — measured for seed 1 at gamma = 0.3127 — "rearrangement" is the opt-in
#: alternative, drawn beside it and labelled where the thesis's stalls).
CH4 = {
    "quick": dict(n=128, seed=1, seeds=(1,), gamma_max=0.046, dgamma_in=1e-4, dgamma_th=1e-4,
                  fine_th=1e-8, th_list=(1e-4, 1e-5, 1e-6, 1e-7, 1e-8), maps_n=128,
                  hertz_n=64, hertz_seed=1, hertz_gamma_max=0.03, err_gamma_max=0.01,
                  phi=0.90, kt=1.0, appj_n=64, appj_seeds=(7,), criterion="thesis"),
    "paper": dict(n=128, seed=1, seeds=tuple(range(1, 31)), gamma_max=0.5, dgamma_in=1e-4,
                  dgamma_th=1e-4, fine_th=1e-8, fine_stall_trials=5000,
                  th_list=(1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10), maps_n=1024,
                  maps_gamma_max=0.5,
                  hertz_n=128, hertz_seed=1, hertz_gamma_max=0.1, err_gamma_max=0.5,
                  phi=0.90, kt=1.0, appj_n=128, appj_seeds=(7, 8, 9, 10, 11),
                  criterion="thesis"),
}

#: Speed/accuracy atlas (appX): the sizes its knobs need (quick: N = 32; paper: N = 128 with
#: size and solver scans up to 4096 / 1024).  Not a thesis figure: chosen to bracket the
#: thesis's N = 128 and N = 1024.
ATLAS = {
    "quick": dict(n=32, seeds=(1, 2), sizes=(16, 32, 64, 128), solver_sizes=(32, 64, 128)),
    "paper": dict(n=128, seeds=(1, 2, 3, 4, 5), sizes=(64, 128, 256, 512, 1024, 2048, 4096),
                  solver_sizes=(64, 128, 256, 512, 1024)),
}


def _fig(grid, source, *, phis=None, kts=None, strain="", note=""):
    return dict(grid=grid, phis=phis, kts=kts, strain=strain, source=source, note=note)


_C33 = "caption: 'These figures are based on numerical results for N = 1024'; Sec. 3.3: 10 samples"
_C128 = "caption: 'based on numerical results for N = 128'; Sec. 3.3: 'five samples'"

#: One row per thesis figure (SPEC §4 names).  ``grid``: "ch3.main", "ch3.small", "ch4.run"
#: (one sample), "ch4.samples" (the averaged samples), "ch4.maps", "ch4.hertz", "appJ", "ch2";
#: ``phis`` / ``kts``: the values the figure shows (None: all of the grid's).
FIGURES = {
    "fig_2_1": _fig("ch2", "SPEC §4 (the thesis has no Chapter 2 figure); Sec. 2.4.1",
                    strain="", note="single particle and contact tests; no packing"),
    "fig_3_2": _fig("ch3.small", "Fig. 3.2 " + _C128, phis=(0.90,), kts=(1e-4,),
                    strain="Delta gamma = 1e-6",
                    note="phi and k_T/k_N not stated in the caption; phi = 0.90, 1e-4 drawn"),
    "fig_3_3": _fig("ch3.main", "Fig. 3.3 " + _C33, phis=(0.90,), kts=(1e-8, 1e-4)),
    "fig_3_4": _fig("ch3.main", "Fig. 3.4 " + _C33, phis=(0.90,), kts=(1e-8, 1e-4, 1.0, 10.0)),
    "fig_3_5": _fig("ch3.main", "Fig. 3.5 " + _C33, phis=(0.90,), kts=(1e-8, 1e-4, 1.0, 10.0)),
    "fig_3_6": _fig("ch3.main", "Fig. 3.6 " + _C33 + "; 0.1 < omega/omega_R < 10",
                    phis=(0.90,), kts=(1e-10, 1e-8, 1e-6, 1e-4, 1e-2)),
    "fig_3_7": _fig("ch3.main", "Fig. 3.7 " + _C33 + "; frictionless", phis=(0.90,),
                    kts=(0.0,)),
    "fig_3_8": _fig("ch3.main", "Fig. 3.8 " + _C33, phis=(0.90,), kts=(1e-8, 1e-4, 1.0, 10.0)),
    "fig_3_9": _fig("ch3.small", "Fig. 3.9 " + _C128, phis=(0.90,), kts=(1e-4,),
                    strain="Delta gamma = 1e-6",
                    note="phi and k_T/k_N not stated in the caption; phi = 0.90, 1e-4 drawn"),
    "fig_3_10": _fig("ch3.small", "Fig. 3.10 caption: 'numerical results for N = 128'; "
                     "Sec. 3.3: five samples", strain="Delta gamma = 1e-6"),
    "fig_3_11": _fig("ch3.main", "Fig. 3.11 caption: 'numerical results for N = 1024'",
                     kts=(0.0, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0, 2.0, 10.0),
                     strain="Delta gamma = 1e-6"),
    "fig_3_12": _fig("ch3.main", "Fig. 3.12 caption: 'numerical results for N = 1024'; scan "
                     "1..5 around the sign change (CH3_SCAN_KTS)"),
    "fig_3_13": _fig("ch3.main", "Fig. 3.13 caption: phi = 0.90, k_T/k_N = 1e-8, 'against "
                     "samples', N = 1024", phis=(0.90,), kts=(1e-8,)),
    "fig_D_1": _fig("ch3.main", "Fig. D.1 caption: phi = 0.90, Z_Th = 2, N = 1024",
                    phis=(0.90,), kts=(1e-8, 1e-4)),
    "fig_D_2": _fig("ch3.main", "Fig. D.2 caption: phi = 0.90, guide line 1/N, N = 1024",
                    phis=(0.90,), kts=(1e-8, 1e-4)),
    "fig_4_1": _fig("ch4.run", "Fig. 4.1 caption: '0 <= gamma <= 0.5 for one sample (N = 128) "
                    "... Delta gamma_Th = Delta gamma_in = 1e-4'",
                    strain="Delta gamma_in = Delta gamma_Th = 1e-4, gamma to 0.5"),
    "fig_4_2": _fig("ch4.run", "Fig. 4.2 caption: 'Delta gamma_Th = 1e-4 and 1e-8 with N = 128'; "
                    "text: no dependence for gamma < 0.08",
                    strain="Delta gamma_in = 1e-4; Delta gamma_Th = 1e-4 and 1e-8",
                    note="where the thesis's plastic criterion stalls on a negative-g branch, "
                    "the opt-in 'rearrangement' criterion's curve is drawn beside it, labelled"),
    "fig_4_3": _fig("ch4.run", "Fig. 4.3 caption: 0.3408 <= gamma <= 0.3413, N = 128",
                    strain="Delta gamma_Th = 1e-8 (Sec. 4.5)",
                    note="the thesis's window lies beyond gamma = 0.3127, where the thesis "
                    "criterion's run of seed 1 stalls; events of our sample are drawn"),
    "fig_4_4": _fig("ch4.maps", "Fig. 4.4 caption: N = 1024", strain="Delta gamma_Th = 1e-8"),
    "fig_4_5": _fig("ch4.maps", "Fig. 4.5 caption: N = 1024, Delta gamma_Th = 1e-8",
                    strain="Delta gamma_Th = 1e-8"),
    "fig_4_6": _fig("ch4.maps", "Fig. 4.6 caption: N = 1024, Delta gamma_Th = 1e-8",
                    strain="Delta gamma_Th = 1e-8"),
    "fig_4_7": _fig("ch4.run", "Fig. 4.7 caption: 0 <= gamma <= 0.002, N = 128",
                    strain="Delta gamma_in = 1e-4"),
    "fig_4_8": _fig("ch4.run", "Fig. 4.8 caption: 0 <= gamma <= 0.002, N = 128",
                    strain="Delta gamma_in = 1e-4"),
    "fig_4_9": _fig("ch4.samples", "Fig. 4.9 caption: 'Delta gamma_Th = 1e-4 ... 30 samples for "
                    "N = 128 ... error bars ... standard deviations'",
                    strain="Delta gamma_in = Delta gamma_Th = 1e-4, gamma to 0.5"),
    "fig_F_1": _fig("ch4.run", "App. F text: harmonic, no projection, along the AQS path",
                    strain="Delta gamma_in = 1e-4, gamma to err_gamma_max"),
    "fig_G_1": _fig("ch4.run", "Fig. G.1 caption: N = 128, Delta gamma_Th from 1e-4 to 1e-10",
                    strain="Delta gamma_in = 1e-4; Delta gamma_Th in th_list"),
    "fig_G_2": _fig("ch4.run", "Fig. G.2 caption: gamma_c against Delta gamma_Th, N = 128; text: "
                    "gamma_c unchanged for Delta gamma_Th <= 1e-6",
                    strain="Delta gamma_Th in th_list"),
    "fig_G_3": _fig("ch4.run", "Fig. G.3 caption: Delta gamma_Th = 1e-10",
                    strain="Delta gamma_Th = 1e-10 (paper) / 1e-8 (quick)",
                    note="frictionless Hertz control at hertz_n"),
    "fig_J_1": _fig("appJ", "App. J.2: 'average over 5 ensembles for each phi and k_T'",
                    phis=(0.86, 0.88, 0.90), kts=(1e-4, 1e-2, 1e-1, 1.0, 10.0),
                    strain="Delta gamma = 1e-7 (linear response)"),
}


def _check(scale: str):
    if scale not in SCALES:
        raise ValueError(f"scale must be 'quick' or 'paper', got {scale!r}")


def ch3_grid(scale: str, which: str = "main") -> dict:
    """Chapter 3 grid ``which`` ('main' or 'small') at ``scale`` (a copy of :data:`CH3`).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Quick scale (N <= 128, minutes) or the thesis's scale.
    which : {"main", "small"}
        The main grid or the small-system grid.

    Returns
    -------
    dict
        ``n``, ``phis`` [dimensionless], ``kts`` (k_T / k_N) [dimensionless], ``seeds``,
        ``increment`` (Delta phi of the compression) [dimensionless], ...
    """
    _check(scale)
    if which not in ("main", "small"):
        raise ValueError(f"which must be 'main' or 'small', got {which!r}")
    return dict(CH3[scale][which])


def ch4_params(scale: str) -> dict:
    """Chapter 4 study parameters at ``scale`` (a copy of :data:`CH4`).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Quick scale (N <= 128, minutes) or the thesis's scale.

    Returns
    -------
    dict
        ``n``, ``phi``, ``kt``, ``seeds``, ``gamma_max`` and the strain steps [dimensionless], ...
    """
    _check(scale)
    return dict(CH4[scale])


def figure_scale(fig: str, scale: str) -> dict:
    """N, samples, phis, kts, strain steps and source of thesis figure ``fig`` at ``scale``.

    Parameters
    ----------
    fig : str
        Thesis figure label, a key of :data:`FIGURES` (e.g. ``"3.4"``).
    scale : {"quick", "paper"}
        Quick scale (N <= 128, minutes) or the thesis's scale.

    Returns
    -------
    dict
        The row of :data:`FIGURES` with ``N``, ``samples``, ``phis``, ``kts`` and ``F_Th``
        [k_N d^{3/2} or k_N d] filled in from the grid the figure uses.
    """
    _check(scale)
    if fig not in FIGURES:
        raise ValueError(f"fig must be one of {sorted(FIGURES)}, got {fig!r}")
    row = dict(FIGURES[fig])
    g = row["grid"]
    c4 = CH4[scale]
    if g.startswith("ch3."):
        grid = CH3[scale][g.split(".")[1]]
        row.update(N=grid["n"], samples=len(grid["seeds"]),
                   phis=row["phis"] or grid["phis"], kts=row["kts"] or grid["kts"],
                   increment=grid["increment"], F_Th=F_TH)
    elif g == "ch4.samples":
        row.update(N=c4["n"], samples=len(c4["seeds"]), phis=(c4["phi"],), kts=(c4["kt"],),
                   F_Th=F_TH, gamma_max=c4["gamma_max"])
    elif g == "ch4.maps":
        row.update(N=c4["maps_n"], samples=1, phis=(c4["phi"],), kts=(c4["kt"],), F_Th=F_TH)
    elif g == "ch4.run":
        row.update(N=c4["n"], samples=1, phis=(c4["phi"],), kts=(c4["kt"],), F_Th=F_TH,
                   gamma_max=c4["gamma_max"])
    elif g == "appJ":
        row.update(N=c4["appj_n"], samples=len(c4["appj_seeds"]), F_Th=F_TH)
    else:
        row.update(N=None, samples=None)
    return row


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (tuple, list)):
        return ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def markdown() -> str:
    """The scale table as Markdown (the body of ``docs/paper-scale.md``).

    Returns
    -------
    str
    """
    lines = ["| Figure | N (paper) | samples (paper) | N (quick) | samples (quick) | phi (paper) "
             "| k_T/k_N (paper) | strain steps | thesis source |",
             "|---|---|---|---|---|---|---|---|---|"]
    for fig in FIGURES:
        p, q = figure_scale(fig, "paper"), figure_scale(fig, "quick")
        src = p["source"] + (f" — {p['note']}" if p["note"] else "")
        lines.append("| " + " | ".join([fig, _fmt(p["N"]), _fmt(p["samples"]), _fmt(q["N"]),
                                          _fmt(q["samples"]), _fmt(p.get("phis")),
                                          _fmt(p.get("kts")), p["strain"] or "-",
                                          src.replace("|", "/")]) + " |")
    lines += ["", "Grids (`thesis_repro.studies.scales`):", ""]
    for sc in SCALES:
        for w in ("main", "small"):
            g = CH3[sc][w]
            lines.append(f"- Chapter 3 `{w}` at {sc}: N = {g['n']}, seeds {_fmt(g['seeds'])}, "
                         f"phi {_fmt(g['phis'])}, k_T/k_N 0 and {_fmt(g['kts'])}, "
                         f"Phi = {g['increment']:g}, intermediate tolerance "
                         f"{_fmt(g['tol_intermediate']) if g['tol_intermediate'] else 'F_Th'}, "
                         f"Delta gamma = {g['dgamma']:g}, F_Th = {F_TH:g}")
        c = CH4[sc]
        lines.append(f"- Chapter 4 at {sc}: N = {c['n']}, samples {len(c['seeds'])} (seeds "
                     f"{c['seeds'][0]}..{c['seeds'][-1]}), gamma to {c['gamma_max']:g}, "
                     f"Delta gamma_in = {c['dgamma_in']:g}, Delta gamma_Th = {c['dgamma_th']:g} "
                     f"(Fig. 4.2: {c['fine_th']:g}; App. G: {_fmt(c['th_list'])}), maps at "
                     f"N = {c['maps_n']}"
                     + (f" (its run to the first event, gamma <= {c['maps_gamma_max']:g})"
                        if "maps_gamma_max" in c else "") + f", Hertz control N = {c['hertz_n']}, App. F to gamma = "
                     f"{c['err_gamma_max']:g}, App. J N = {c['appj_n']} x "
                     f"{len(c['appj_seeds'])}")
        a = ATLAS[sc]
        lines.append(f"- atlas at {sc}: N = {a['n']}, seeds {_fmt(a['seeds'])}, sizes "
                     f"{_fmt(a['sizes'])}, solver sizes {_fmt(a['solver_sizes'])}")
    lines.append(f"- G_NA scan (C9, both scales): k_T/k_N {_fmt(CH3_SCAN_KTS)}")
    return "\n".join(lines) + "\n"


__all__ = ["SCALES", "F_TH", "CH3", "CH3_SCAN_KTS", "CH4", "ATLAS", "FIGURES", "ch3_grid",
           "ch4_params", "figure_scale", "markdown"]


if __name__ == "__main__":      # python -m thesis_repro.studies.scales  -> the table of docs/paper-scale.md
    print(markdown(), end="")
