"""The paper run's records redraw figures without computing (thesis_repro.app.paper).

Store under test: ``paper/results`` of the checkout when it exists (the committed paper-scale
records, checked against the paper grids of thesis_repro.studies.scales), else a tiny fixture store
computed here (N = 16, two samples; the same units and parameters structure as the paper
grids).  ``THESIS_REPRO_PAPER_RESULTS`` names another store (checked at the paper scale).

Asserted: every record the redrawn figures need is in the store (a missing one fails, named);
Figs 3.5, 3.11, D.1, 4.1, 4.9 and G.2 are drawn from it with computing switched off, each saying its
N, samples and scale, and no record is written; a store lacking one record raises
NotComputedError naming it; the provenance sums the per-record CPU times.
"""
import json
import os
import shutil
from pathlib import Path

import pytest

from thesis_repro.studies import ch3_spectra as ch3, ch4_aqs as ch4_runs
from thesis_repro.app import paper
from thesis_repro.protocols.aqs import Event
from thesis_repro.app.runner import repo_root
from thesis_repro.store.records import NotComputedError, Store

FIXTURE = {"ch3": dict(n=16, phis=(0.9,), kts=(1e-4,), seeds=(1, 2), increment=1e-2,
                       tol_intermediate=1e-10),
           "ch4": dict(n=16, seeds=(1, 2), gamma_max=0.02, dgamma_in=1e-4, dgamma_th=1e-4,
                       criterion="thesis", th_list=(1e-4, 1e-6, 1e-8))}
FIGS = ("fig_3_5", "fig_3_11", "fig_D_1", "fig_4_1", "fig_4_9", "fig_G_2")


def _committed():
    env = os.environ.get("THESIS_REPRO_PAPER_RESULTS")
    p = Path(env) if env else repo_root() / "paper" / "results"
    return p if p.is_dir() and Store(p).names() else None


def _build_fixture(root: Path):
    mp = pytest.MonkeyPatch()
    try:
        mp.setenv("THESIS_REPRO_RESULTS", str(root))
        for k in ("THESIS_REPRO_NO_COMPUTE", "THESIS_REPRO_WORKERS", "THESIS_REPRO_SCHEDULER"):
            mp.delenv(k, raising=False)
        c3, c4 = FIXTURE["ch3"], FIXTURE["ch4"]
        ch3.run(c3["n"], c3["phis"], (0.0,) + c3["kts"], c3["seeds"], increment=c3["increment"],
                tol_intermediate=c3["tol_intermediate"], **paper.CH3_OPTS)
        R = ch4_runs.coarse_runs("harmonic", c4["n"], c4["seeds"], c4["gamma_max"],
                                 c4["dgamma_th"], c4["dgamma_in"], workers=1)
        ch4_runs.path_summaries("harmonic", c4["n"], c4["seeds"], c4["gamma_max"],
                                c4["dgamma_th"], c4["dgamma_in"], workers=1)
        # App. G branches of the first sample's first event (N = 16 seed 1: gamma_c ~ 0.0144)
        c = R[c4["seeds"][0]]
        assert c.events, "fixture run has no plastic event to branch from"
        g0 = Event.of(c.events[0]).gamma_minus
        for th in c4["th_list"][1:]:
            ch4_runs.branch_run("harmonic", c4["n"], c4["seeds"][0], g0 + 2e-4, th, c)
    finally:
        mp.undo()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """(root, grids, scale, figures) of the store under test: a committed store is checked for
    the figures its manifest promises (every figure without a manifest)."""
    root = _committed()
    if root is not None:
        return root, paper.grids("paper"), "paper", paper.shipped_figures(root) or FIGS
    root = tmp_path_factory.mktemp("paper_fixture") / "results"
    _build_fixture(root)
    return root, FIXTURE, "fixture", FIGS


def _count(root):
    st = Store(root)
    return {n: len(st.keys(n)) for n in st.names()}


def test_no_record_missing(store):
    root, g, _, figs = store
    assert figs, "a manifest that promises no figure"
    miss = paper.missing(root, g, figs)
    assert not miss, f"{len(miss)} records missing from {root}, first: {miss[0]}"


def test_redraw_without_computing(store, tmp_path):
    root, g, scale, figs = store
    before = _count(root)
    done = paper.redraw(root, g, tmp_path, scale, figs)
    assert set(done) == set(figs)
    for f in figs:
        for ext in ("png", "pdf", "csv"):
            assert (tmp_path / f"{f}.{ext}").stat().st_size > 0
        head = (tmp_path / f"{f}.csv").read_text().splitlines()[0]
        meta = json.loads(head.split(" ", 2)[2])
        assert meta["scale"] == scale and meta["N"] in (g["ch3"]["n"], g["ch4"]["n"])
        assert meta["samples"] >= 1
    if "fig_4_9" in figs:
        assert json.loads((tmp_path / "fig_4_9.csv").read_text().splitlines()[0]
                          .split(" ", 2)[2])["samples"] == len(g["ch4"]["seeds"])
    assert _count(root) == before, "the redraw wrote records (it computed something)"


def test_missing_record_is_named(store, tmp_path):
    """Copy of the store without the last Chapter 4 sample (its path summary and its run):
    check and redraw both name it."""
    root, g, scale, figs = store
    if "fig_4_9" not in figs:
        figs = tuple(figs) + ("fig_4_9",)
    cp = tmp_path / "results"
    shutil.copytree(root, cp)
    par, _ = ch4_runs.run_params("harmonic", g["ch4"]["n"], g["ch4"]["seeds"][-1],
                                 g["ch4"]["gamma_max"], g["ch4"]["dgamma_th"],
                                 g["ch4"]["dgamma_in"])
    from thesis_repro.store.records import unit_key
    for unit, p in ((ch4_runs.PATH_UNIT, dict(run=par, fields=list(ch4_runs.PATH_FIELDS))),
                    (ch4_runs.RUN_UNIT, par)):
        for ext in ("json", "npz"):
            (cp / unit / f"{unit_key(unit, p)}.{ext}").unlink(missing_ok=True)
    miss = paper.missing(cp, g, figs)
    assert len(miss) == 1 and miss[0].startswith(ch4_runs.PATH_UNIT)
    with pytest.raises(NotComputedError, match=f"seed={g['ch4']['seeds'][-1]} "):
        paper.redraw(cp, g, tmp_path / "figs", scale, figs)


def test_provenance_sums_cpu_times(store, tmp_path):
    root, _, scale, _ = store
    out = paper.write_provenance(root, tmp_path / "provenance.json")
    prov = json.loads(out.read_text())
    assert prov["total"]["records"] == sum(_count(root).values())
    import csv
    rows = list(csv.DictReader(out.with_suffix(".csv").open()))
    assert len(rows) == prov["total"]["records"]
    # a summary whose run is in the store carries that run's CPU: counted once, in the run
    assert abs(prov["total"]["cpu_s"] - sum(float(r["cpu_s"] or 0.0) for r in rows
                                            if r["counted"] != "False")) < 1e-6
    assert prov["machine"]["cpus"] >= 1 and prov["date"]
    if scale == "fixture":      # every record of the fixture was computed here, with CPU time
        assert prov["total"]["without_cpu"] == 0 and prov["total"]["cpu_s"] > 0
    assert (tmp_path / "provenance.md").read_text().count("|") > 10


def test_docs_table_is_the_code_table():
    """docs/paper-scale.md carries the table of thesis_repro.studies.scales verbatim (one source)."""
    from thesis_repro.studies import scales
    doc = (repo_root() / "docs" / "paper-scale.md").read_text()
    assert scales.markdown() in doc, "regenerate with: python -m thesis_repro.studies.scales"
    for fig in ("fig_3_2", "fig_3_5", "fig_4_9", "fig_G_2", "fig_J_1"):
        assert f"| {fig} |" in doc


def test_report_shows_headline_thesis_and_scale(tmp_path):
    """A recorded headline, thesis number, scale, N and samples reach the report row and the
    'Beside the thesis' line."""
    from thesis_repro.app import report
    line = report.record_claim("C9", measured={"k*": 2.1}, tolerance="3 s.e.",
                               verdict="reproduced", headline="k* = 2.11 +- 0.11",
                               thesis="G_NA ~ 0 at k_T/k_N = 2.0", scale="quick", N=128,
                               samples=3, test="t")
    summary = report.build_summary(None, [line], scale="quick")
    ours, th, sc = report.claim_headline(summary["claims"]["C9"])
    assert (ours, th, sc) == ("k* = 2.11 +- 0.11", "G_NA ~ 0 at k_T/k_N = 2.0",
                              "quick, N = 128, 3 samples")
    md, html = report.write_report(summary, tmp_path, tmp_path)
    text = md.read_text()
    assert "C9: thesis G_NA ~ 0 at k_T/k_N = 2.0 — ours k* = 2.11 +- 0.11 (quick, N = 128, " \
           "3 samples)" in text
    assert "k* = 2.11 +- 0.11" in html.read_text()


def test_claims_side_by_side_lists_every_claim_at_both_scales():
    """One row per claim of the report's table; a claim's quick and paper verdicts, headlines
    and scales in its row, the thesis's number once; a claim run at neither scale says so."""
    from thesis_repro.app.report import CLAIMS
    rec = dict(thesis="G_NA ~ 0 at k_T/k_N = 2.0")
    quick = {"claims": {"C9": {"verdict": "reproduced", "records": [dict(
        rec, headline="k* = 2.23 +- 0.15", scale="quick", N=128, samples=3)]}}}
    pap = {"claims": {"C9": {"verdict": "FAIL (not reproduced)", "records": [dict(
        rec, headline="k* = 1.93 +- 0.01", scale="paper", N=1024, samples=10)]}}}
    rows = paper.claims_side_by_side(quick, pap).strip().splitlines()[2:]
    assert len(rows) == len(CLAIMS) == 22
    c9 = next(r for r in rows if r.startswith("| C9 "))
    for s in ("G_NA ~ 0 at k_T/k_N = 2.0", "reproduced", "k* = 2.23 +- 0.15 (quick, N = 128, "
              "3 samples)", "FAIL (not reproduced)", "k* = 1.93 +- 0.01 (paper, N = 1024"):
        assert s in c9, s
    assert c9.count("G_NA ~ 0") == 1
    c1 = next(r for r in rows if r.startswith("| C1 "))
    assert c1.count("not run") == 2


def test_chapters_draw_their_paper_figures_from_the_shipped_records(tmp_path):
    """The chapters that ``paper/manifest.json`` lists under ``chapter_figures`` execute at the
    paper scale from the committed records with computing switched off (what
    ``thesis-repro figures --scale paper --results paper/results`` does), draw every figure
    listed, each saying the paper scale and the N of the thesis's figure (the scales table;
    a figure without a packing, Fig. 2.1, or outside the thesis, the atlas, any N), and write
    no record."""
    from thesis_repro.app.runner import execute_chapter, resolve_chapter
    from thesis_repro.studies import scales
    root = repo_root() / "paper" / "results"
    man = json.loads((root.parent / "manifest.json").read_text())
    chapters = man["chapter_figures"]
    assert chapters, "the manifest lists no chapter executed at the paper scale"
    before = _count(root)
    env = {"THESIS_REPRO_SCALE": "paper", "THESIS_REPRO_RESULTS": str(root),
           "THESIS_REPRO_FIGURES": str(tmp_path), "THESIS_REPRO_NO_COMPUTE": "1",
           "THESIS_REPRO_FIGURE_CHECK": "error"}
    for name, figs in chapters.items():
        run = execute_chapter(resolve_chapter(name, repo_root() / "chapters"),
                              tmp_path / f"{name}.ipynb", env=env, timeout=900)
        assert run.ok, f"{name} at the paper scale from {root}: {run.error}"
        for f in figs:
            meta = json.loads((tmp_path / f"{f}.csv").read_text().splitlines()[0]
                              .split(" ", 2)[2])
            # the thesis's figures carry the N of its captions; the atlas's (not in the
            # thesis) the scale only
            want = scales.figure_scale(f, "paper")["N"] if f in scales.FIGURES else None
            assert meta["scale"] == "paper" and (want is None or meta["N"] == want), (f, meta)
    assert _count(root) == before, "a chapter wrote records (it computed something)"
