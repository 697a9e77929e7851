"""The HTML book (thesis_repro.app.book) in a real browser: headless Chromium opens the index and a
chapter page built from a tiny executed notebook (made here, no chapter is run), and the test
asserts what a reader would notice: no broken image, no broken link, no horizontal overflow at
1280 px, and a claims table of 22 rows that fits in a few screens.

Chromium is Debian's ``chromium`` (``.ci/run`` installs it when missing).  The page is measured
by a copy of it with a small script appended that writes the measurements into the DOM on the
window's load event; ``--dump-dom`` prints that DOM and ``--screenshot`` the picture, in one
browser start per page.  Set THESIS_REPRO_SCREENSHOTS=<dir> to keep the screenshots.
"""
import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import nbformat
import numpy as np
import pytest

from thesis_repro.app.book import write_book
from thesis_repro.app.figures import figure_output, new_figure, read_figure_meta, save_figure
from thesis_repro.app.report import CLAIMS, build_summary

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or (
    "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)
WIDTH = 1280
SCREEN_H = 800
#: "fits in a few screens": at most three 800-px screens for the 22 claim rows
MAX_SCREENS = 3

PROBE = """
<script>
window.addEventListener('load', function () {
  var d = document.documentElement, out = {};
  out.scrollWidth = Math.max(d.scrollWidth, document.body.scrollWidth);
  out.images = Array.from(document.images).map(function (im) {
    return {src: (im.getAttribute('src') || '').slice(0, 60), ok: im.complete && im.naturalWidth > 0};
  });
  out.links = Array.from(document.querySelectorAll('a[href]')).map(function (a) {
    return a.getAttribute('href'); });
  out.ids = Array.from(document.querySelectorAll('[id]')).map(function (e) { return e.id; });
  var t = document.getElementById('claims-table');
  out.claimsHeight = t ? t.getBoundingClientRect().height : null;
  out.claimRows = t ? t.querySelectorAll('tr').length - 1 : null;
  var p = document.createElement('pre');
  p.id = 'thesis-repro-probe';
  p.style.display = 'none';
  p.textContent = JSON.stringify(out);
  document.body.appendChild(p);
});
</script>
"""


def _browse(page: Path, shot: Path) -> dict:
    """Open ``page`` (a copy with the probe appended, beside it so relative links resolve) in
    headless Chromium at 1280 px; write a screenshot; return the probe's measurements."""
    probe_page = page.with_name(f".probe-{page.name}")
    probe_page.write_text(page.read_text().replace("</body>", PROBE + "</body>"))
    with tempfile.TemporaryDirectory(prefix="thesis-repro-chromium-") as profile:
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
               f"--window-size={WIDTH},{SCREEN_H * MAX_SCREENS}", "--hide-scrollbars",
               "--virtual-time-budget=5000", f"--screenshot={shot}", "--dump-dom",
               probe_page.as_uri()]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    probe_page.unlink()
    m = re.search(r'<pre id="thesis-repro-probe"[^>]*>(.*?)</pre>', proc.stdout, re.S)
    assert m, f"no probe output from Chromium (exit {proc.returncode}): {proc.stderr[-1500:]}"
    keep = os.environ.get("THESIS_REPRO_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(keep) / shot.name)
    import html as _html
    return json.loads(_html.unescape(m.group(1)))


@pytest.fixture(scope="module")
def book(tmp_path_factory):
    """Figures dir with two figures, one executed chapter notebook showing them (as
    save_figure shows them in a kernel), a long printed line, and a validation summary in
    which every claim carries a long record (the details must stay collapsed)."""
    fdir = tmp_path_factory.mktemp("book") / "figures"
    meta = dict(N=16, samples=2, scale="quick")
    caps = {}
    for name in ("fig_3_2", "fig_3_10"):
        fig, ax = new_figure()
        x = np.linspace(0.8, 0.9, 5)
        ax.plot(x, x ** 2, "o-", label="simulation")
        ax.plot(x, x ** 2, "x--", label="theory")
        ax.set_xlabel("phi")
        ax.set_ylabel("G [G*]")
        ax.legend()
        paths = save_figure(fig, name, {"phi": x}, meta, outdir=fdir, caption=f"test {name}")
        caps[name] = read_figure_meta(paths["csv"])["caption"]
    nb = nbformat.v4.new_notebook()
    inj = nbformat.v4.new_code_cell("__file__ = 'ch3_demo.py'")
    inj.metadata["tags"] = ["injected-parameters"]
    code = nbformat.v4.new_code_cell("print(numbers)")
    code.outputs = [nbformat.v4.new_output("stream", name="stdout",
                                           text="x" * 3000 + "\n" + " ".join(["1.2345e-05"] * 400))]
    for name in ("fig_3_2", "fig_3_10"):
        data, md = figure_output(name, fdir / f"{name}.png", caps[name])
        code.outputs.append(nbformat.v4.new_output("display_data", data=data, metadata=md))
    nb.cells = [inj, nbformat.v4.new_markdown_cell("# Chapter 3 — demo\n\nSome text."), code]
    nbformat.write(nb, str(fdir / "ch3_demo.ipynb"))
    outcomes = {"tests": [{"nodeid": f"validation/test_x.py::test_{c}", "outcome": "passed",
                           "duration": 0.1, "message": "", "claims": [c]} for c in CLAIMS]}
    records = [{"claim": c, "measured": {"rel_err": 1.234e-13,
                                          "values": list(np.linspace(0, 1, 40))},
                "tolerance": "rel_err < 1e-10 " + "(origin of the tolerance) " * 20,
                "verdict": "reproduced", "figures": ["fig_3_10"], "note": "n" * 600}
               for c in CLAIMS]
    summary = build_summary(outcomes, records, fdir, scale="quick")
    runs = [{"name": "ch3_demo", "ok": True, "seconds": 1.0}]
    index = write_book(fdir, summary, runs)
    return fdir, index


def _check_links(page: Path, found: dict):
    ids = set(found["ids"])
    for href in found["links"]:
        assert not re.match(r"^[a-z]+://", href), f"{page.name}: external link {href!r}"
        target, _, frag = href.partition("#")
        tpath = page.parent / target if target else page
        assert tpath.exists(), f"{page.name}: broken link {href!r}"
        if frag:
            target_ids = ids if not target else set(
                re.findall(r"""id=['"]([^'"]+)['"]""", tpath.read_text()))
            assert frag in target_ids, f"{page.name}: link {href!r} to a missing anchor"


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not found (Debian package 'chromium'; "
                                             ".ci/run installs it)")
def test_index_in_chromium(book):
    fdir, index = book
    found = _browse(index, fdir.parent / "index.png")
    assert found["scrollWidth"] <= WIDTH, f"horizontal overflow: {found['scrollWidth']} px"
    bad = [i["src"] for i in found["images"] if not i["ok"]]
    assert found["images"] and not bad, f"broken images: {bad}"
    _check_links(index, found)
    assert found["claimRows"] == len(CLAIMS)
    assert found["claimsHeight"] <= MAX_SCREENS * SCREEN_H, \
        f"claims table {found['claimsHeight']:.0f} px tall"
    for name in ("fig_3_2", "fig_3_10"):
        assert f"ch3_demo.html#{name}" in found["links"]
    assert "ch3_demo.html" in found["links"]


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not found (Debian package 'chromium'; "
                                             ".ci/run installs it)")
def test_chapter_page_in_chromium(book):
    fdir, _ = book
    page = fdir / "ch3_demo.html"
    text = page.read_text()
    assert "<script src=" not in text, "the chapter page loads a script from elsewhere"
    assert "__file__" not in text, "the injected cell is shown"
    found = _browse(page, fdir.parent / "chapter.png")
    assert found["scrollWidth"] <= WIDTH, f"horizontal overflow: {found['scrollWidth']} px"
    imgs = [i for i in found["images"] if i["src"].startswith("data:image/png")]
    assert len(imgs) == 2 and all(i["ok"] for i in found["images"]), found["images"]
    assert {"fig_3_2", "fig_3_10"} <= set(found["ids"])
    _check_links(page, found)
    assert "index.html" in found["links"]


def test_book_without_summary_or_notebooks(tmp_path):
    """An empty figure folder still gets an index that says no validation has run."""
    index = write_book(tmp_path)
    assert "No validation summary yet" in index.read_text()
