"""The chapters as an HTML book: every executed chapter notebook rendered by nbconvert, plus an
index page with the claims table and links to every chapter and figure.

Layout, all in the figure folder (so that pages, notebooks and figure files sit side by side and
every link is a plain relative file name)::

    index.html                    claims C1-C22: thesis statement, our headline number, verdict,
                                  thumbnail, details in a collapsible block; chapters; figures
    <chapter>.html                the executed notebook <chapter>.ipynb (nbconvert, lab template)
    fig_<n>.png / .pdf / .csv     written by the chapters (thesis_repro.app.figures)

Chapter pages are nbconvert's ``lab`` HTML with three changes made through nbconvert's own
template inheritance (a small Jinja template extending ``lab/index.html.j2``): no script tags
(require.js, MathJax and mermaid are fetched from a CDN by the stock template; the chapters have
no LaTeX, widgets or diagrams, and the book must open offline), a navigation bar (index,
previous, next chapter), and a few CSS rules that keep long printed lines and figures inside a
1280 px wide window.  The cell thesis-repro injects (the chapter's ``__file__``) is removed
with nbconvert's TagRemovePreprocessor.  Figures are inline because
:func:`thesis_repro.app.figures.save_figure` displays each one in the notebook, with its caption and
links to its files.

The claim data are the validation summary of :mod:`thesis_repro.app.report` (``build_summary``):
per claim the verdict, the recorded measurements (``record_claim``), tolerances, notes, tests and
figures.  The "headline number" of a claim is its first recorded headline (with its scale, N and
samples), else the first value of its first recorded measurement
(tests record the decisive number first; a claim whose tests record no number says so and how
many of its tests passed); everything else is in the details block.
"""
from __future__ import annotations

import html
import os
from pathlib import Path

BOOK_CSS = """
.book-nav{position:sticky;top:0;z-index:10;background:#f6f8fa;border-bottom:1px solid #ccc;
  padding:6px 12px;font-family:sans-serif;font-size:14px}
.book-nav a{margin-right:1.5em}
main{max-width:1200px;margin:0 auto}
.jp-OutputArea-output pre,.jp-RenderedText pre{white-space:pre-wrap;overflow-wrap:anywhere}
.jp-RenderedHTMLCommon img,.jp-OutputArea-output img{max-width:100%;height:auto}
.jp-RenderedHTMLCommon table{display:block;max-width:100%;overflow-x:auto}
figure.thesis-figure{margin:0.5em 0}
figure.thesis-figure figcaption{font-family:sans-serif;font-size:13px;color:#333}
"""

_TEMPLATE = """{%- extends 'lab/index.html.j2' -%}
{%- block html_head_js -%}{%- endblock html_head_js -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block html_head_css -%}<style type="text/css">{{ resources.book_css }}</style>
{%- endblock html_head_css -%}
{%- block body_header -%}{{ super() }}
<nav class="book-nav">{{ resources.book_nav }}</nav>
{%- endblock body_header -%}
"""

INDEX_CSS = """
body{font-family:sans-serif;margin:0 auto;padding:0 16px;max-width:1240px;font-size:14px;
  line-height:1.35}
table{border-collapse:collapse;width:100%;table-layout:fixed}
td,th{border:1px solid #ccc;padding:3px 5px;vertical-align:top;text-align:left;
  overflow-wrap:anywhere}
th{background:#f0f0f0}
.PASS{background:#e3f6e3}.FAIL{background:#fbe1e1}.other{background:#fff6d6}
img.thumb{max-height:46px;max-width:100%;display:block}
details summary{cursor:pointer;color:#0645ad}
details[open]{background:#fff}
.small{font-size:12px;color:#444}
ul.figs{columns:2;column-gap:2em;padding-left:1.2em}
ul.figs li{break-inside:avoid;margin-bottom:2px}
"""


def _rel(path, start) -> str:
    return os.path.relpath(Path(path).resolve(), Path(start).resolve())


def chapter_notebooks(figures_dir) -> list[Path]:
    """Executed chapter notebooks ``<chapter>.ipynb`` of ``figures_dir`` in reading order
    (not ``*.failed.ipynb`` or other variants).

    Parameters
    ----------
    figures_dir : str or Path
        Folder the chapters were executed into.

    Returns
    -------
    list of Path
    """
    from thesis_repro.app.runner import _rank, chapter_prefix
    d = Path(figures_dir)
    if not d.is_dir():
        return []
    nbs = [p for p in d.glob("*.ipynb") if "." not in p.stem and chapter_prefix(p)]
    return sorted(nbs, key=_rank)


def _title(nb) -> str:
    for c in nb.cells:
        if c.cell_type == "markdown":
            for line in c.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return ""


def _figures_of(nb) -> list[tuple[str, str]]:
    """(figure name, caption) of every figure displayed in the notebook, in order."""
    out = []
    for c in nb.cells:
        for o in c.get("outputs", []):
            md = (o.get("metadata") or {}).get("thesis_repro") or {}
            if o.get("output_type") == "display_data" and md.get("figure"):
                out.append((md["figure"], md.get("caption", "")))
    return out


def _exporter():
    from jinja2 import DictLoader
    from nbconvert import HTMLExporter
    from nbconvert.preprocessors import TagRemovePreprocessor

    exp = HTMLExporter(template_name="lab",
                       extra_loaders=[DictLoader({"thesis_book.html.j2": _TEMPLATE})],
                       template_file="thesis_book.html.j2")
    exp.register_preprocessor(TagRemovePreprocessor(remove_cell_tags=("injected-parameters",)),
                              enabled=True)
    return exp


def _write_atomic(path: Path, text: str):
    from thesis_repro.kernel.atomic import write_text
    write_text(path, text)


def render_chapter(nb_path, html_path, *, nav_html: str = "", exporter=None) -> Path:
    """Render one executed notebook to HTML with nbconvert (atomic write).

    Parameters
    ----------
    nb_path, html_path : str or Path
        Executed notebook and the HTML file to write.
    nav_html : str
        HTML of the navigation bar (links relative to ``html_path``).
    exporter : nbconvert.HTMLExporter, optional
        Reused exporter (default: a new one with the book's template).

    Returns
    -------
    Path
        ``html_path``.
    """
    import nbformat
    exp = exporter if exporter is not None else _exporter()
    nb = nbformat.read(str(nb_path), as_version=4)
    body, _ = exp.from_notebook_node(nb, resources={"book_nav": nav_html, "book_css": BOOK_CSS,
                                                    "metadata": {"name": _title(nb) or
                                                                 Path(nb_path).stem}})
    html_path = Path(html_path)
    _write_atomic(html_path, body)
    return html_path


def _verdict_class(verdict: str) -> str:
    if verdict.startswith(("PASS", "reproduced")):
        return "PASS"
    if verdict.startswith(("FAIL", "not reproduced")):
        return "FAIL"
    return "other"


def headline(entry: dict, limit: int = 120) -> str:
    """The claim's first recorded headline number with its scale (``report.claim_headline``);
    for a claim that records no headline, the first value of its
    first recorded measurement, as ``name = value``.

    Parameters
    ----------
    entry : dict
        One claim of the validation summary (:func:`thesis_repro.app.report.build_summary`).
    limit : int
        Longest text kept, in characters (longer is cut with "...").

    Returns
    -------
    str
        "" when the claim recorded nothing.
    """
    from thesis_repro.app.report import claim_headline, fmt_value
    ours, _, scale = claim_headline(entry)
    if ours:        # the first (decisive) headline; the others are in the details block
        text = ours.split(" | ")[0]
        text = text if len(text) <= limit else text[:limit - 3] + "..."
        return text + (f" [{scale.split(' | ')[0]}]" if scale else "")
    for r in entry.get("records", []):
        m = r.get("measured")
        if isinstance(m, dict) and m:
            names = []
            while isinstance(m, dict) and m:       # nested records: follow the first entry
                k, m = next(iter(m.items()))
                names.append(str(k))
            text = f"{', '.join(names)} = {fmt_value(m)}"
        elif m not in (None, "", {}):
            text = fmt_value(m)
        else:
            continue
        return text if len(text) <= limit else text[:limit - 3] + "..."
    tests = entry.get("tests", [])
    if tests:
        passed = sum(t.get("outcome") == "passed" for t in tests)
        return f"no number recorded; {passed} of {len(tests)} tests passed"
    return ""


def _short(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[:limit - 3].rstrip() + "..."


def write_book(figures_dir, summary: dict | None = None, runs: list | None = None, *,
               out_dir=None) -> Path:
    """Render every executed chapter notebook of ``figures_dir`` and write ``index.html``.

    Parameters
    ----------
    figures_dir : path
        Folder of the figures and executed notebooks.
    summary : dict, optional
        Validation summary (:func:`thesis_repro.app.report.build_summary`); without it the claims
        table says that no validation has run.
    runs : list of dict, optional
        Chapter runs of this command (``ChapterRun.as_dict()``, ``cached`` for kept ones): their
        status and time are shown; a failed chapter's last good page stays linked, marked failed.
    out_dir : path, optional
        Where the pages go; default ``figures_dir`` (pages link figure files by relative path).

    Returns
    -------
    Path
        The index page.
    """
    import nbformat

    from thesis_repro.app.figures import figure_label, read_figure_meta
    from thesis_repro.app.report import CLAIMS, FIGURES

    fdir = Path(figures_dir)
    out = Path(out_dir) if out_dir is not None else fdir
    out.mkdir(parents=True, exist_ok=True)
    runs_by = {r["name"]: r for r in (runs or [])}
    nbs = chapter_notebooks(fdir)
    exp = _exporter() if nbs else None
    chapters = []          # (stem, title, html name, [(figure, caption)])
    loaded = [(p, nbformat.read(str(p), as_version=4)) for p in nbs]
    for i, (p, nb) in enumerate(loaded):
        links = ["<a href='index.html'>Index</a>"]
        if i > 0:
            links.append(f"<a href='{html.escape(loaded[i - 1][0].stem)}.html'>&larr; "
                         f"{html.escape(_short(_title(loaded[i - 1][1]) or loaded[i - 1][0].stem, 50))}</a>")
        if i + 1 < len(loaded):
            links.append(f"<a href='{html.escape(loaded[i + 1][0].stem)}.html'>"
                         f"{html.escape(_short(_title(loaded[i + 1][1]) or loaded[i + 1][0].stem, 50))}"
                         " &rarr;</a>")
        page = out / f"{p.stem}.html"
        render_chapter(p, page, nav_html=" ".join(links), exporter=exp)
        chapters.append((p.stem, _title(nb) or p.stem, page.name, _figures_of(nb)))
    fig_page = {f: (page, cap) for _, _, page, figs in chapters for f, cap in figs}

    def fig_href(f):
        page = fig_page.get(f, (None, ""))[0]
        return f"{page}#{f}" if page else _rel(fdir / f"{f}.png", out)

    h = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
         "<meta name='viewport' content='width=device-width, initial-scale=1'>"
         "<title>thesis_repro: the thesis reproduced</title>"
         f"<style>{INDEX_CSS}</style></head><body>",
         "<h1>Eigenvalue analysis of amorphous solids of frictional grains under AQS shear: "
         "reproduced</h1>"]
    if summary is not None:
        claims = summary.get("claims", {})
        counts = {}
        for e in claims.values():
            k = _verdict_class(e["verdict"])
            counts[k] = counts.get(k, 0) + 1
        h.append(f"<p class='small'>Scale <b>{html.escape(str(summary.get('scale') or '?'))}"
                 f"</b> · validation of {html.escape(str(summary.get('time', '')))} · "
                 f"{counts.get('PASS', 0)} reproduced or passed, {counts.get('FAIL', 0)} failed "
                 f"or not reproduced, {counts.get('other', 0)} other · "
                 + ("<a href='report.html'>full validation report</a>"
                    if (out / "report.html").exists() else "") + "</p>")
    else:
        claims = {}
        h.append("<p>No validation summary yet: run <code>thesis-repro validate</code> or "
                 "<code>thesis-repro reproduce</code>.</p>")
    h.append("<h2 id='claims'>Claims</h2><table id='claims-table'><colgroup>"
             "<col style='width:4.5%'><col style='width:40%'><col style='width:23%'>"
             "<col style='width:15%'><col style='width:8%'><col style='width:9.5%'></colgroup>"
             "<tr><th>Claim</th><th>Thesis statement</th><th>Our headline number</th>"
             "<th>Verdict</th><th>Figure</th><th>Details</th></tr>")
    from thesis_repro.app.report import fmt_value
    for cid in CLAIMS:
        e = claims.get(cid)
        section, statement, _ = CLAIMS[cid]
        if e is None:
            h.append(f"<tr class='other'><td>{cid}</td><td>{html.escape(statement)} "
                     f"<span class='small'>({html.escape(section)})</span></td><td>-</td>"
                     "<td>not yet computed</td><td>-</td><td>-</td></tr>")
            continue
        figs = [f for f in e.get("figures", []) if (fdir / f"{f}.png").exists()]
        thumb = (f"<a href='{html.escape(fig_href(figs[0]))}'><img class='thumb' "
                 f"alt='{html.escape(figure_label(figs[0]))}' "
                 f"src='{html.escape(_rel(fdir / (figs[0] + '.png'), out))}'></a>") if figs else "-"
        det = []
        for r in e.get("records", []):
            det.append(f"<div><b>measured</b>: {html.escape(fmt_value(r.get('measured')))}</div>")
            if r.get("tolerance") not in (None, ""):
                det.append(f"<div><b>tolerance</b>: {html.escape(fmt_value(r.get('tolerance')))}"
                           "</div>")
            if r.get("note"):
                det.append(f"<div><b>note</b>: {html.escape(str(r['note']))}</div>")
        for t in e.get("tests", []):
            det.append(f"<div class='small'>test <code>{html.escape(t['nodeid'])}</code>: "
                       f"{html.escape(t['outcome'])}"
                       + (f" &mdash; {html.escape(t['message'])}" if t.get("message") else "")
                       + "</div>")
        if figs:
            det.append("<div>figures: " + ", ".join(
                f"<a href='{html.escape(fig_href(f))}'>{html.escape(figure_label(f))}</a>"
                for f in figs) + "</div>")
        verdict = e["verdict"]
        det.insert(0, f"<div><b>verdict</b>: {html.escape(verdict)}</div>")
        h.append(f"<tr class='{_verdict_class(verdict)}' id='{cid}'><td>{cid}</td>"
                 f"<td>{html.escape(statement)} <span class='small'>({html.escape(section)})"
                 f"</span></td><td>{html.escape(headline(e) or '-')}</td>"
                 f"<td>{html.escape(_short(verdict, 60))}</td><td>{thumb}</td>"
                 f"<td><details><summary>details</summary>{''.join(det)}</details></td></tr>")
    h.append("</table>")

    h.append("<h2 id='chapters'>Chapters</h2><table><colgroup><col style='width:55%'>"
             "<col style='width:12%'><col style='width:33%'></colgroup>"
             "<tr><th>Chapter</th><th>Status</th><th>Figures</th></tr>")
    shown = set()
    for stem, title, page, figs in chapters:
        shown.add(stem)
        r = runs_by.get(stem)
        if r is None:
            status, cls = "executed earlier", "other"
        elif r.get("ok"):
            status = "ok (kept)" if r.get("cached") else f"ok, {r.get('seconds', 0):.0f} s"
            cls = "PASS"
        else:
            status, cls = f"last run FAILED: {r.get('error', '')} (page from the last good run)", \
                "FAIL"
        flinks = ", ".join(f"<a href='{html.escape(page)}#{html.escape(f)}'>"
                           f"{html.escape(figure_label(f))}</a>" for f, _ in figs) or "-"
        h.append(f"<tr class='{cls}'><td><a href='{html.escape(page)}'>{html.escape(title)}</a>"
                 f"</td><td>{html.escape(status)}</td><td>{flinks}</td></tr>")
    for name, r in runs_by.items():
        if name not in shown and not r.get("ok"):
            failed = fdir / f"{name}.failed.ipynb"
            link = (f" (<a href='{html.escape(_rel(failed, out))}'>notebook with the error</a>)"
                    if failed.exists() else "")
            h.append(f"<tr class='FAIL'><td>{html.escape(name)}</td><td>FAILED: "
                     f"{html.escape(r.get('error', ''))}{link}</td><td>-</td></tr>")
    h.append("</table>")

    present = sorted((p.stem for p in fdir.glob("fig_*.png")),
                     key=lambda f: (FIGURES.index(f), "") if f in FIGURES else (len(FIGURES), f))
    h.append(f"<h2 id='figures'>Figures ({len(present)})</h2><ul class='figs'>")
    for f in present:
        cap = fig_page.get(f, (None, ""))[1] or read_figure_meta(fdir / f"{f}.csv").get("caption", "")
        for sep in (": ", ". "):          # the figure number is the link text already
            if cap.startswith(figure_label(f) + sep):
                cap = cap[len(figure_label(f) + sep):]
                break
        files = " ".join(f"<a href='{html.escape(_rel(fdir / f'{f}.{ext}', out))}'>{ext}</a>"
                         for ext in ("png", "pdf", "csv") if (fdir / f"{f}.{ext}").exists())
        h.append(f"<li><a href='{html.escape(fig_href(f))}'>{html.escape(figure_label(f))}</a> "
                 f"<span class='small'>{html.escape(cap)} [{files}]</span></li>")
    h.append("</ul></body></html>")
    index = out / "index.html"
    _write_atomic(index, "\n".join(h) + "\n")
    return index


__all__ = ["write_book", "render_chapter", "chapter_notebooks", "headline", "BOOK_CSS"]
