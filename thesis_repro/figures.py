"""Figure output shared by the chapters: one style, PNG + PDF + CSV per figure (SPEC §4).

Each figure is written as ``fig_<number>.png``, ``.pdf`` and ``.csv`` (the numbers behind it,
with a commented header of metadata: N, samples, scale, parameters, package version).
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {
    "figure.figsize": (5.0, 3.6),
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 7,
    "lines.markersize": 4,
}


def scale_from_env(default: str = "quick") -> str:
    """Scale of a chapter run: ``THESIS_REPRO_SCALE`` ('quick' or 'paper')."""
    s = os.environ.get("THESIS_REPRO_SCALE", default)
    if s not in ("quick", "paper"):
        raise ValueError(f"THESIS_REPRO_SCALE must be 'quick' or 'paper', got {s!r}")
    return s


def figure_dir() -> Path:
    """Output folder for figures: ``THESIS_REPRO_FIGURES`` (default ./figures), created."""
    d = Path(os.environ.get("THESIS_REPRO_FIGURES", "figures"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def new_figure(nrows=1, ncols=1, **kw):
    """A matplotlib figure in the package style."""
    with plt.rc_context(STYLE):
        return plt.subplots(nrows, ncols, **kw)


def save_figure(fig, name: str, columns: dict, meta: dict, outdir=None) -> dict:
    """Write ``name``.png/.pdf/.csv atomically and close the figure.

    Parameters
    ----------
    fig : matplotlib Figure
    name : str
        Thesis figure id, e.g. ``"fig_3_2"``.
    columns : dict of str -> 1-D array
        The plotted numbers; columns of unequal length are padded with empty cells.
    meta : dict
        Must hold at least ``N``, ``samples`` and ``scale``; stored as JSON in the CSV header
        and in the PNG/PDF metadata.

    Returns
    -------
    dict of str -> Path
    """
    for key in ("N", "samples", "scale"):
        if key not in meta:
            raise ValueError(f"meta must contain {key!r} (SPEC §4)")
    from . import __version__
    meta = {**meta, "package_version": __version__}
    outdir = Path(outdir) if outdir is not None else figure_dir()
    outdir.mkdir(parents=True, exist_ok=True)
    paths = {}
    desc = json.dumps(meta, default=str)
    for ext in ("png", "pdf"):
        path = outdir / f"{name}.{ext}"
        tmp = outdir / f".{name}.tmp.{ext}"
        md = {"Title": name, "Subject": desc} if ext == "pdf" else {"Title": name, "Description": desc}
        fig.savefig(tmp, metadata=md, bbox_inches="tight")
        os.replace(tmp, path)
        paths[ext] = path
    plt.close(fig)
    path = outdir / f"{name}.csv"
    tmp = outdir / f".{name}.tmp.csv"
    keys = list(columns)
    cols = [np.atleast_1d(np.asarray(columns[k])) for k in keys]
    nrow = max((c.shape[0] for c in cols), default=0)
    with open(tmp, "w", newline="") as fh:
        fh.write(f"# {name} {desc}\n")
        w = csv.writer(fh)
        w.writerow(keys)
        for r in range(nrow):
            w.writerow([repr(float(c[r])) if r < c.shape[0] and np.isreal(c[r]) else
                        (str(c[r]) if r < c.shape[0] else "") for c in cols])
    os.replace(tmp, path)
    paths["csv"] = path
    return paths
