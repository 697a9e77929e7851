"""The chapters read like the thesis: prose carries the argument, code is a call and a plot.

Each chapter in ``chapters/`` is a jupytext percent script.  Its lines are counted the way a
reader meets them (non-blank lines only):

* *prose*: lines of ``# %% [markdown]`` cells;
* *code*: lines of code cells that are not comments (the jupytext header is neither).

The project's standard for a chapter is at least 40 % prose, ``prose / (prose + code) >= 0.40``:
the thesis's step, what the figure shows, what was measured and where it differs, with the
numbers read from stored records.  A chapter imports only study modules, the figure helpers,
the scales and the report: computation and checks live in the package and in tests/validation,
so a chapter cannot grow its own physics.
"""
import ast
from pathlib import Path

import pytest

CHAPTERS = sorted((Path(__file__).resolve().parents[1] / "chapters").glob("*.py"))
MIN_PROSE = 0.40   # the standard the project sets for every chapter

# what a chapter may import from the package: the study modules (parameters and the units a
# sweep runs), the figure helpers, the scales and the claim records
ALLOWED = {
    "thesis_repro.studies.ch3_spectra", "thesis_repro.studies.ch4_aqs", "thesis_repro.studies.appJ_g0",
    "thesis_repro.studies.appG_precursor", "thesis_repro.studies.appX_atlas", "thesis_repro.studies.verlet_accuracy",
    "thesis_repro.studies.verlet_errors", "thesis_repro.studies.verlet_orders", "thesis_repro.studies.verlet_reference",
    "thesis_repro.studies.appendices", "thesis_repro.app.figures",
    "thesis_repro.studies.scales", "thesis_repro.app.report",
    "thesis_repro.app.runner",   # progress bars forwarded to the runner's terminal, nothing else
}
STDLIB_OK = {"numpy", "os", "pathlib", "math"}


def cells(path: Path):
    """[(kind, [lines])] of a percent script: kind 'markdown' or 'code' (header dropped)."""
    out, kind, buf = [], None, []
    for line in path.read_text().splitlines():
        if line.startswith("# %%"):
            if kind is not None:
                out.append((kind, buf))
            kind, buf = ("markdown" if "[markdown]" in line else "code"), []
        elif kind is not None:
            buf.append(line)
    if kind is not None:
        out.append((kind, buf))
    return out


def line_counts(path: Path) -> tuple[int, int]:
    """(prose, code) non-blank line counts of a chapter (see the module docstring)."""
    prose = code = 0
    for kind, lines in cells(path):
        for ln in lines:
            s = ln.strip()
            if not s:
                continue
            if kind == "markdown":
                prose += 1
            elif not s.startswith("#"):
                code += 1
    return prose, code


def prose_fraction(path: Path) -> float:
    p, c = line_counts(path)
    return p / (p + c) if p + c else 0.0


def test_chapters_found():
    assert len(CHAPTERS) >= 10


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[c.stem for c in CHAPTERS])
def test_prose_fraction(chapter):
    p, c = line_counts(chapter)
    assert p / (p + c) >= MIN_PROSE, (f"{chapter.name}: {p} prose lines against {c} code lines "
                                      f"({p / (p + c):.0%} prose, standard {MIN_PROSE:.0%})")


def _imports(path: Path):
    code = "\n".join("\n".join(ls) for k, ls in cells(path) if k == "code")
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            if node.module in ("thesis_repro", "thesis_repro.studies", "thesis_repro.app"):
                for a in node.names:       # "from thesis_repro.studies import ch3_spectra"
                    yield f"{node.module}.{a.name}"
            else:
                yield node.module


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[c.stem for c in CHAPTERS])
def test_chapter_imports_only_studies_figures_scales_report(chapter):
    bad = sorted({m for m in _imports(chapter)
                  if m not in ALLOWED and m.split(".")[0] not in STDLIB_OK})
    assert not bad, f"{chapter.name} imports {bad}: move that computation into a study module"


def test_chapters_print_claims_from_the_store(tmp_path, capsys):
    """The verdict helpers the chapters use: without a summary every claim is 'not yet
    computed'; verdict_counts counts the stored verdicts and nothing else."""
    from thesis_repro.app.report import print_claims, verdict_counts
    print_claims("C7", "C11", results_dir=tmp_path)
    out = capsys.readouterr().out
    assert out.count("not yet computed") == 2 and "C7 (" in out and "C11 (" in out
    summary = {"claims": {"C1": {"verdict": "reproduced"}, "C2": {"verdict": "reproduced"},
                          "C3": {"verdict": "partly reproduced"}}}
    assert verdict_counts(summary) == {"partly reproduced": 1, "reproduced": 2}
    assert verdict_counts(None) == {}
