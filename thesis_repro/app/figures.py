"""Figure output shared by the chapters: one style, PNG + PDF + CSV per figure (SPEC §4).

Each figure is written as ``fig_<number>.png``, ``.pdf`` and ``.csv`` (the numbers behind it,
with a commented header of metadata: N, samples, scale, parameters, package version, and a
caption line such as "Fig. 3.10: theory vs simulated G. N = 128, 3 samples, quick scale.").

Before it is written every figure is drawn once and read back by :func:`check_figure`: every
panel with data has x and y labels, every curve of a panel with several curves is named in a
legend, colour that encodes a value has a colour bar, and no two pieces of text (tick labels,
axis labels, offset texts, titles, legends, annotations) overlap on the drawn canvas.
``THESIS_REPRO_FIGURE_CHECK`` decides what a problem does: ``warn`` (default: a warning, and
the problems are kept in the figure's metadata), ``error`` (:class:`FigureCheckError`; the test
suite runs the chapters this way) or ``off``.

Inside a notebook kernel the figure is also shown in the notebook, as an inline PNG with its
caption and links to the PNG/PDF/CSV files beside the notebook (the HTML book of
:mod:`thesis_repro.app.book` renders these outputs).
"""
from __future__ import annotations

import base64
import csv
import html
import io
import json
import sys
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from thesis_repro.kernel import atomic
from thesis_repro.store import settings  # noqa: E402

STYLE = {
    "figure.figsize": (5.0, 3.6),
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 7,
    "lines.markersize": 4,
    # panels, colour bars and legends laid out so that their texts do not collide
    "figure.constrained_layout.use": True,
}


def scale_from_env(default: str = "quick") -> str:
    """Scale of a chapter run, 'quick' or 'paper'.

    :func:`thesis_repro.store.settings.scale` (``THESIS_REPRO_SCALE``, set by
    ``thesis-repro --scale``).

    Parameters
    ----------
    default : str
        The scale when the variable is unset.

    Returns
    -------
    str
        ``"quick"`` or ``"paper"``.
    """
    return settings.scale(default)


def figure_dir() -> Path:
    """Output folder for figures when ``save_figure`` is given none, created.

    :func:`thesis_repro.store.settings.figures_dir` (``THESIS_REPRO_FIGURES``, default
    ./figures).

    Returns
    -------
    Path
        The folder (it exists on return).
    """
    d = settings.figures_dir()
    d.mkdir(parents=True, exist_ok=True)
    return d


def new_figure(nrows=1, ncols=1, **kw):
    """A matplotlib figure in the package style.

    Parameters
    ----------
    nrows, ncols : int
        Panel grid.
    **kw
        Passed to ``matplotlib.pyplot.subplots`` (e.g. ``figsize`` [inch], ``sharey``).

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : Axes or ndarray of Axes
    """
    with plt.rc_context(STYLE):
        return plt.subplots(nrows, ncols, **kw)


class SavedFigure(dict):
    """Paths written by :func:`save_figure` (``{"png": ..., "pdf": ..., "csv": ...}``), shown in
    a notebook as one short line rather than the paths (under ``thesis-repro`` they are in the
    chapter's staging folder until the chapter has run to its end)."""

    def __repr__(self):
        name = Path(next(iter(self.values()))).stem if self else "?"
        return f"<figure {name}: {', '.join(self)}>"


class FigureCheckError(ValueError):
    """A figure a reader cannot read (missing label or legend entry, colour without a colour
    bar, overlapping text); raised by :func:`save_figure` when ``THESIS_REPRO_FIGURE_CHECK=error``."""


def figure_label(name: str) -> str:
    """``"Fig. 3.10"`` for ``"fig_3_10"``, ``"Fig. X.1"`` for ``"fig_X_1"``.

    Parameters
    ----------
    name : str
        Figure id.

    Returns
    -------
    str
    """
    parts = name.split("_")
    if len(parts) >= 3 and parts[0] == "fig":
        return "Fig. " + ".".join(parts[1:])
    return name


def caption_line(name: str, meta: dict, caption: str | None = None) -> str:
    """One-line caption: figure number, what it shows, and N, samples, scale from ``meta``.

    Parameters
    ----------
    name : str
        Figure id, e.g. ``"fig_3_2"``.
    meta : dict
        Figure metadata (``N``, ``samples``, ``scale``, ...).
    caption : str, optional
        What the figure shows, in a few words.

    Returns
    -------
    str
    """
    what = (caption or meta.get("caption") or "").strip().rstrip(".")
    n_s = meta.get("samples")
    samples = f"{n_s} sample{'' if n_s == 1 else 's'}" if isinstance(n_s, int) else \
        f"samples: {n_s}"
    tail = f"N = {meta.get('N')}, {samples}, {meta.get('scale')} scale."
    return f"{figure_label(name)}: {what}. {tail}" if what else f"{figure_label(name)}. {tail}"


def _data_artists(ax):
    """What a legend must name on ``ax``: curves/markers in data coordinates (not axhline-like
    reference lines), scatter and fill collections, errorbar containers (as one artist each).
    Quiver fields and images are not curves (they need axis labels and, if coloured, a colour
    bar)."""
    from matplotlib.collections import LineCollection, PathCollection, PolyCollection
    from matplotlib.quiver import Quiver
    inside = set()
    out = []
    for c in ax.containers:
        kids = [a for a in c.get_children() if a is not None]
        if kids:
            inside.update(id(a) for a in kids)
            out.append((c.get_label(), c))
    for ln in ax.lines:
        if id(ln) in inside or not ln.get_visible():
            continue
        if not ln.get_transform().contains_branch(ax.transData):
            continue          # axhline/axvline: a reference level, described by the axis label
        x = np.asarray(ln.get_xdata(), dtype=float)
        if x.size == 0:
            continue
        out.append((ln.get_label(), ln))
    for col in ax.collections:
        if id(col) in inside or not col.get_visible() or isinstance(col, Quiver):
            continue
        if isinstance(col, (PathCollection, PolyCollection, LineCollection)):
            if len(col.get_paths()) or len(col.get_offsets()):
                out.append((col.get_label(), col))
    return out


def _has_data(ax):
    return bool(_data_artists(ax) or ax.images
                or any(c.get_visible() for c in ax.collections))


def _colour_mappables(ax):
    """Collections and images whose colour encodes an array of values."""
    out = []
    for m in list(ax.collections) + list(ax.images):
        arr = m.get_array()
        if arr is None or not m.get_visible():
            continue
        a = np.asarray(arr, dtype=float).ravel()
        a = a[np.isfinite(a)]
        if a.size and np.ptp(a) > 0:
            out.append(m)
    return out


def _text_boxes(fig, renderer):
    """(description, window bbox) of every visible, non-empty text of the drawn figure."""
    boxes = []

    def add(what, t):
        if t is not None and t.get_visible() and t.get_text().strip():
            bb = t.get_window_extent(renderer)
            if bb.width > 0 and bb.height > 0:
                boxes.append((f"{what} {t.get_text()!r}", bb))

    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            add("title", ax.title)
            continue
        tag = ax.get_label() or f"panel {fig.axes.index(ax) + 1}"
        for nm, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * max(abs(lo), abs(hi), 1e-300)
            for minor, ticks in ((False, axis.get_major_ticks()), (True, axis.get_minor_ticks())):
                for tk in ticks:
                    loc = tk.get_loc()
                    if loc is None or not (lo - eps <= loc <= hi + eps):
                        continue
                    for lab in (tk.label1, tk.label2):
                        add(f"{tag} {nm}{' minor' if minor else ''} tick label", lab)
            add(f"{tag} {nm} label", axis.label)
            add(f"{tag} {nm} offset text", axis.get_offset_text())
        for t in (ax.title, getattr(ax, "_left_title", None), getattr(ax, "_right_title", None)):
            add(f"{tag} title", t)
        for t in ax.texts:
            add(f"{tag} text", t)
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            boxes.append((f"{tag} legend", leg.get_window_extent(renderer)))
    for t in fig.texts:
        add("figure text", t)
    add("suptitle", getattr(fig, "_suptitle", None))
    for leg in fig.legends:
        boxes.append(("figure legend", leg.get_window_extent(renderer)))
    return boxes


def check_figure(fig, *, margin_px: float = 0.5) -> list[str]:
    """Problems a reader of the drawn figure would meet (empty list: none).

    Draws the figure once (Agg) and checks, for every panel that shows data:
    x and y axis labels (a panel sharing its y axis with a labelled panel of the same figure
    needs none), a legend entry for every curve when the panel has more than one, a colour bar
    for every collection or image whose colour encodes values (one colour bar may serve panels
    with the same colour map and limits) and a label on every colour bar; and, over the whole
    figure, no two visible texts whose drawn bounding boxes overlap by more than ``margin_px``
    on each side [pixels at the figure's dpi] (boxes that only touch are not an overlap).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to check.
    margin_px : float
        Overlap tolerated on each side [pixels].

    Returns
    -------
    list of str
        One line per problem, naming the panel and the text or artist.
    """
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    problems = []
    cbar_axes = set()
    with_cbar = []
    for ax in fig.axes:
        for m in list(ax.collections) + list(ax.images):
            cb = getattr(m, "colorbar", None)
            if cb is not None:
                with_cbar.append(m)
                cbar_axes.add(id(cb.ax))
        cb = getattr(ax, "_colorbar", None)
        if cb is not None:
            cbar_axes.add(id(ax))
    legend_labels = set()
    for leg in [ax.get_legend() for ax in fig.axes] + list(fig.legends):
        if leg is not None:
            legend_labels.update(t.get_text() for t in leg.get_texts())
    for i, ax in enumerate(fig.axes):
        tag = ax.get_title() or ax.get_label() or f"panel {i + 1}"
        if id(ax) in cbar_axes:
            if not (ax.get_ylabel().strip() or ax.get_xlabel().strip()):
                problems.append(f"{tag}: colour bar without a label")
            continue
        if not ax.get_visible() or not ax.axison or not _has_data(ax):
            continue
        if not ax.get_xlabel().strip():
            shared = [o for o in ax.get_shared_x_axes().get_siblings(ax) if o is not ax]
            if not any(o.get_xlabel().strip() for o in shared):
                problems.append(f"{tag}: no x axis label")
        if not ax.get_ylabel().strip():
            shared = [o for o in ax.get_shared_y_axes().get_siblings(ax) if o is not ax]
            if not any(o.get_ylabel().strip() for o in shared):
                problems.append(f"{tag}: no y axis label")
        arts = _data_artists(ax)
        if len(arts) > 1:
            for lab, art in arts:
                if not lab or lab.startswith("_") or lab not in legend_labels:
                    problems.append(f"{tag}: a {type(art).__name__} "
                                    f"{'without a label' if not lab or lab.startswith('_') else repr(lab)}"
                                    " is not named in a legend")
        for m in _colour_mappables(ax):
            if m in with_cbar:
                continue
            lim = m.get_clim()
            if not any(o.get_cmap().name == m.get_cmap().name and o.get_clim() == lim
                       for o in with_cbar):
                problems.append(f"{tag}: colour encodes values ({type(m).__name__}) but there "
                                "is no colour bar")
    boxes = _text_boxes(fig, renderer)
    for a in range(len(boxes)):
        wa, ba = boxes[a]
        for b in range(a + 1, len(boxes)):
            wb, bb = boxes[b]
            dx = min(ba.x1, bb.x1) - max(ba.x0, bb.x0)
            dy = min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
            if dx > 2 * margin_px and dy > 2 * margin_px:
                problems.append(f"overlapping text: {wa} and {wb} ({dx:.1f} x {dy:.1f} px)")
    return problems


def tidy_log_axes(fig):
    """The package's rule for log axes (applied by :func:`save_figure`): no labels on minor
    ticks (on a narrow panel spanning about a decade they run into each other), and an axis
    showing fewer than two labelled decades is widened to a fifth of a decade beyond whole
    decades, so that it keeps two labels to read the scale by, clear of the panel's corners.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Changed in place.
    """
    from matplotlib.ticker import NullFormatter
    for ax in fig.axes:
        for axis, get, set_ in ((ax.xaxis, ax.get_xlim, ax.set_xlim),
                                (ax.yaxis, ax.get_ylim, ax.set_ylim)):
            if axis.get_scale() != "log":
                continue
            axis.set_minor_formatter(NullFormatter())
            lo, hi = get()
            a, b = sorted((lo, hi))
            if not (a > 0 and np.isfinite(b)):
                continue
            majors = [t for t in axis.get_majorticklocs() if a * (1 - 1e-9) <= t <= b * (1 + 1e-9)]
            if len(majors) < 2:
                na, nb = 10.0 ** np.floor(np.log10(a)), 10.0 ** np.ceil(np.log10(b))
                if nb <= na * 1.0001:
                    nb = na * 10.0
                # a fifth of a decade beyond the decades: their labels then sit inside the
                # panel, not on its corners, where they would run into the other axis's labels
                na, nb = na / 10.0 ** 0.2, nb * 10.0 ** 0.2
                set_((na, nb) if lo <= hi else (nb, na))


def _check_mode() -> str:
    return settings.figure_check()


def _in_kernel() -> bool:
    ip = sys.modules.get("IPython")
    if ip is None:
        return False
    shell = ip.get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


def figure_output(name: str, png: Path, caption: str) -> tuple[dict, dict]:
    """Notebook display data of a saved figure: the PNG inline (base64) in an HTML
    ``<figure id=name>`` with its caption and links to the PNG/PDF/CSV files beside the
    notebook.

    Parameters
    ----------
    name : str
        Figure id.
    png : Path
        The saved PNG (the PDF and CSV sit beside it).
    caption : str
        Caption line.

    Returns
    -------
    data : dict
        Display data by MIME type.
    metadata : dict
    """
    data = base64.b64encode(Path(png).read_bytes()).decode("ascii")
    links = " · ".join(f"<a href='{html.escape(name)}.{ext}'>{ext}</a>"
                       for ext in ("png", "pdf", "csv"))
    body = (f"<figure class='thesis-figure' id='{html.escape(name)}'>"
            f"<img src='data:image/png;base64,{data}' alt='{html.escape(figure_label(name))}' "
            "style='max-width:100%;height:auto'>"
            f"<figcaption>{html.escape(caption)} ({links})</figcaption></figure>")
    return ({"text/html": body, "text/plain": caption},
            {"thesis_repro": {"figure": name, "caption": caption}})


def _show_in_notebook(name: str, png: Path, caption: str):
    from IPython.display import display
    data, md = figure_output(name, png, caption)
    display(data, raw=True, metadata=md)


def save_figure(fig, name: str, columns: dict, meta: dict, outdir=None, *,
                caption: str | None = None) -> dict:
    """Write ``name``.png/.pdf/.csv atomically and close the figure.

    Parameters
    ----------
    fig : matplotlib Figure
        The drawn figure (closed afterwards).
    name : str
        Thesis figure id, e.g. ``"fig_3_2"``.
    columns : dict of str -> 1-D array
        The plotted numbers; columns of unequal length are padded with empty cells.
    meta : dict
        Must hold at least ``N``, ``samples`` and ``scale``; stored as JSON in the CSV header
        and in the PNG/PDF metadata.
    outdir : str or Path, optional
        Output folder (default :func:`figure_dir`).
    caption : str, optional
        What the figure shows, in a few words; the stored caption line adds N, samples, scale
        (:func:`caption_line`).

    Returns
    -------
    SavedFigure
        dict of str -> Path.

    Raises
    ------
    FigureCheckError
        With ``THESIS_REPRO_FIGURE_CHECK=error``, if :func:`check_figure` finds a problem.
    """
    for key in ("N", "samples", "scale"):
        if key not in meta:
            raise ValueError(f"meta must contain {key!r} (SPEC §4)")
    from thesis_repro import __version__
    mode = _check_mode()
    tidy_log_axes(fig)
    problems = check_figure(fig) if mode != "off" else []
    if problems:
        text = f"{name}: " + "; ".join(problems)
        if mode == "error":
            plt.close(fig)
            raise FigureCheckError(text)
        warnings.warn(f"figure check: {text}", stacklevel=2)
    meta = {**meta, "caption": caption_line(name, meta, caption), "package_version": __version__}
    if problems:
        meta["figure_check"] = problems
    outdir = Path(outdir) if outdir is not None else figure_dir()
    outdir.mkdir(parents=True, exist_ok=True)
    paths = SavedFigure()
    desc = json.dumps(meta, default=str)
    for ext in ("png", "pdf"):
        path = outdir / f"{name}.{ext}"
        md = ({"Title": name, "Subject": meta["caption"], "Keywords": desc} if ext == "pdf"
              else {"Title": name, "Description": desc, "Comment": meta["caption"]})
        with atomic.replacing(path) as tmp:
            fig.savefig(tmp, metadata=md, bbox_inches="tight", format=ext)
        paths[ext] = path
    plt.close(fig)
    path = outdir / f"{name}.csv"
    keys = list(columns)
    cols = [np.atleast_1d(np.asarray(columns[k])) for k in keys]
    nrow = max((c.shape[0] for c in cols), default=0)
    buf = io.StringIO(newline="")
    buf.write(f"# {name} {desc}\n")
    w = csv.writer(buf)
    w.writerow(keys)
    for r in range(nrow):
        w.writerow([repr(float(c[r])) if r < c.shape[0] and np.isreal(c[r]) else
                    (str(c[r]) if r < c.shape[0] else "") for c in cols])
    atomic.write_text(path, buf.getvalue())
    paths["csv"] = path
    if _in_kernel():
        _show_in_notebook(name, paths["png"], meta["caption"])
    return paths


def read_figure_meta(csv_path) -> dict:
    """The metadata JSON of a figure's CSV header (``{}`` if absent or unreadable).

    Parameters
    ----------
    csv_path : str or Path
        A figure CSV written by :func:`save_figure`.

    Returns
    -------
    dict
    """
    try:
        with open(csv_path) as fh:
            first = fh.readline()
    except OSError:
        return {}
    parts = first[1:].strip().split(" ", 1) if first.startswith("#") else []
    if len(parts) != 2:
        return {}
    try:
        d = json.loads(parts[1])
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


def fold_lees_edwards(q, L: float, gamma: float = 0.0):
    """Positions folded into the primary box of the Lees–Edwards frame [d].

    ``x - gamma y (mod L)`` and ``y (mod L)`` (SPEC §3: the image of a grain crossing the top
    boundary is shifted by gamma L in x).

    Parameters
    ----------
    q : array_like, shape (N, >=2)
        Positions [d] (further columns ignored).
    L : float
        Box side [d].
    gamma : float
        Shear strain of the frame [dimensionless].

    Returns
    -------
    x, y : ndarray
        The folded coordinates [d].
    """
    q = np.asarray(q, float)
    return np.mod(q[:, 0] - q[:, 1] * gamma, L), np.mod(q[:, 1], L)


def quiver_field(ax, x, y, vec, *, title=None, vlim=None, scale=None, size=8, width=None,
                 xlabel="x - gamma y (mod L) [d]"):
    """A field of per-grain vectors: arrows (x, y), colour the rotational component l.

    One symmetric colour scale ``+-vlim``; without ``vlim`` arrows only.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The panel.
    x, y : array_like
        Grain positions [d] (e.g. :func:`fold_lees_edwards`).
    vec : array_like, shape (N, 3)
        The per-grain vectors (x, y, l components).
    title : str, optional
        Panel title.
    vlim : float, optional
        Colour limit of l (:func:`rotation_vlim`); None: no colours.
    scale : float, optional
        Arrow length per unit of ``vec`` [d] (None: matplotlib's autoscale).
    size : int
        Marker size of the coloured points [pt^2].
    width : float, optional
        Arrow shaft width (fraction of the plot width, matplotlib's ``quiver``).
    xlabel : str
        Label of the x axis.

    Returns
    -------
    matplotlib.collections.PathCollection or None
        The scatter of the colours (for a colour bar), or None without ``vlim``.
    """
    v = np.asarray(vec, float).reshape(len(x), 3)
    sc = None
    if vlim is not None:
        sc = ax.scatter(x, y, s=size, c=v[:, 2], cmap="coolwarm", vmin=-vlim, vmax=vlim)
    kw = dict(angles="xy")
    if scale is not None:
        kw.update(scale_units="xy", scale=1.0 / scale)
    if width is not None:
        kw["width"] = width
    ax.quiver(x, y, v[:, 0], v[:, 1], **kw)
    ax.set_aspect("equal")
    if title is not None:
        ax.set_title(title, fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("y [d]")
    return sc


def rotation_vlim(*vecs) -> float:
    """Common colour limit of the rotational components of ``(N, 3)`` fields (> 0).

    Parameters
    ----------
    *vecs : array_like
        The fields, each reshaped to ``(N, 3)``.

    Returns
    -------
    float
        max |l| over all fields (at least 1e-300).
    """
    return max(max(float(np.abs(np.asarray(v).reshape(-1, 3)[:, 2]).max()) for v in vecs),
               1e-300)


def dos_panel(ax, omega, curves, *, title=None, ylabel="D(omega) [t0]"):
    """Log–log density of states; empty bins (D = 0) are not drawn (log axis).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The panel.
    omega : array_like
        Bin centres [1/t0].
    curves : list of (array_like, str, dict)
        ``[(D, fmt, kwargs)]``: the density of states on the bin centres [t0], its format string
        and keywords of ``Axes.loglog``.
    title : str, optional
        Panel title.
    ylabel : str
        Label of the y axis.
    """
    omega = np.asarray(omega, float)
    for D, fmt, kw in curves:
        D = np.asarray(D, float)
        ax.loglog(omega[D > 0], D[D > 0], fmt, **kw)
    if title is not None:
        ax.set_title(title)
    ax.set_xlabel("omega [1/t0]")
    ax.set_ylabel(ylabel)


def mark_settings(ax, thesis: float, quick: float, axis: str = "x"):
    """Mark a knob's thesis setting (red dashed) and quick-scale setting (green dotted).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The panel.
    thesis : float
        The thesis's value of the knob (in the units of the axis).
    quick : float
        The quick scale's value of the knob (in the units of the axis).
    axis : str
        ``"x"``: vertical lines at x; otherwise horizontal lines at y.
    """
    f = ax.axvline if axis == "x" else ax.axhline
    f(thesis, color="C3", ls="--", lw=1, label="thesis")
    f(quick, color="C2", ls=":", lw=1.5, label="quick scale")
