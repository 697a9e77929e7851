"""Notebooks in CI: every chapter in chapters/ executes as a notebook at the
quick scale (jupytext -> nbclient, no allow-errors), with the kernel started from this
interpreter (no kernelspec needed).

Each chapter has a time limit (THESIS_REPRO_NOTEBOOK_TIMEOUT seconds, default 900): a chapter
that is too slow at the quick scale fails here instead of slowing CI unboundedly.  Results and
figures go to a temporary folder shared by the session (set THESIS_REPRO_RESULTS to reuse a
store between runs).  The executed notebooks are kept beside the figures in that folder.  Each
chapter is then executed a second time with THESIS_REPRO_NO_COMPUTE=1, as `thesis-repro figures`
does: it must succeed from the stored records alone.
"""
import os
from pathlib import Path

import pytest

from thesis_repro.app.runner import discover_chapters, execute_chapter, repo_root

CHAPTERS = discover_chapters(repo_root() / "chapters")
TIMEOUT = float(os.environ.get("THESIS_REPRO_NOTEBOOK_TIMEOUT", "900"))


@pytest.fixture(scope="session")
def outdirs(tmp_path_factory):
    base = tmp_path_factory.mktemp("notebooks")
    results = Path(os.environ["THESIS_REPRO_RESULTS"]) if os.environ.get("THESIS_REPRO_RESULTS") \
        else base / "results"
    # every figure of every chapter is checked at save time (tests/test_figure_labels.py)
    return {"THESIS_REPRO_SCALE": "quick", "THESIS_REPRO_FIGURES": str(base / "figures"),
            "THESIS_REPRO_RESULTS": str(results), "THESIS_REPRO_FIGURE_CHECK": "error"}


def test_chapters_present():
    """Chapter 5 at least is always there, so the parametrised list below is never empty."""
    assert any(c.stem == "ch5_conclusions" for c in CHAPTERS)


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[c.stem for c in CHAPTERS])
def test_chapter_executes_as_notebook(chapter, outdirs):
    out = Path(outdirs["THESIS_REPRO_FIGURES"]) / f"{chapter.stem}.ipynb"
    run = execute_chapter(chapter, out, env=outdirs, timeout=TIMEOUT)
    assert run.ok, (f"{chapter.name} failed as a notebook after {run.seconds:.1f} s: {run.error}"
                    f" (executed notebook with the traceback: {out})")
    assert out.exists()
    # `thesis-repro figures`: the same chapter from stored results only.  A computation that does
    # not go through the store's records raises NotComputedError here (no recomputation)
    again = Path(outdirs["THESIS_REPRO_FIGURES"]) / f"{chapter.stem}.from_store.ipynb"
    run2 = execute_chapter(chapter, again, env={**outdirs, "THESIS_REPRO_NO_COMPUTE": "1"},
                           timeout=TIMEOUT)
    assert run2.ok, (f"{chapter.name} failed with THESIS_REPRO_NO_COMPUTE=1 (stored results only) "
                     f"after {run2.seconds:.1f} s: {run2.error} (notebook: {again})")
