"""Run settings: one module reads the environment, and it rejects bad values in one line.

The package's functions take their choices (store, workers, scheduler, figure folder, scale) as
arguments; where one is not given they ask :mod:`thesis_repro.store.settings`, the only module that
touches ``os.environ``.  Checked mechanically on the source, like the layer rules."""
import ast
from pathlib import Path

import pytest

from thesis_repro.store import settings

PKG = Path(__file__).resolve().parents[1] / "thesis_repro"


def _environment_reads(path: Path) -> list[int]:
    """Lines of ``path`` that use ``os.environ``, ``os.getenv``, ``os.putenv`` or import them."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text())):
        if (isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv", "putenv",
                                                              "unsetenv")
                and isinstance(node.value, ast.Name) and node.value.id == "os"):
            lines.append(node.lineno)
        elif isinstance(node, ast.ImportFrom) and node.module == "os" and any(
                a.name in ("environ", "getenv", "putenv") for a in node.names):
            lines.append(node.lineno)
    return lines


def test_only_settings_reads_the_environment():
    found = {p.relative_to(PKG).as_posix(): _environment_reads(p)
             for p in sorted(PKG.rglob("*.py"))}
    others = {name: ln for name, ln in found.items() if ln and name != "store/settings.py"}
    assert not others, f"modules reading os.environ besides store/settings.py: {others}"
    assert found["store/settings.py"]                 # the detector does see a reader


@pytest.mark.parametrize("var, value, fn", [
    ("THESIS_REPRO_SCALE", "huge", settings.scale),
    ("THESIS_REPRO_WORKERS", "two", settings.workers),
    ("THESIS_REPRO_WORKERS", "0", settings.workers),
    ("THESIS_REPRO_NO_COMPUTE", "maybe", settings.compute_enabled),
    ("THESIS_REPRO_FIGURE_CHECK", "loud", settings.figure_check),
])
def test_bad_value_is_one_line_error_naming_the_variable(monkeypatch, var, value, fn):
    monkeypatch.setenv(var, value)
    with pytest.raises(ValueError) as exc:
        fn()
    msg = str(exc.value)
    assert var in msg and f"got {value}" in msg.replace("'", "") and "\n" not in msg


def test_values_and_defaults(monkeypatch, tmp_path):
    for var in ("THESIS_REPRO_SCALE", "THESIS_REPRO_WORKERS", "THESIS_REPRO_SCHEDULER",
                "THESIS_REPRO_NO_COMPUTE", "THESIS_REPRO_RESULTS"):
        monkeypatch.delenv(var, raising=False)
    assert settings.scale() == "quick" and settings.workers() is None
    assert settings.scheduler() is None and settings.compute_enabled()
    assert settings.results_root() == Path("results")
    monkeypatch.setenv("THESIS_REPRO_SCALE", "paper")
    monkeypatch.setenv("THESIS_REPRO_WORKERS", "3")
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "TRUE")
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(tmp_path))
    assert settings.scale() == "paper" and settings.workers() == 3
    assert not settings.compute_enabled() and settings.results_root() == tmp_path
    from thesis_repro.store.records import Store
    assert Store().root == tmp_path and not Store().computing()
    assert Store(compute=True).computing()          # an explicit argument wins


def test_overriding_restores(monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_SCALE", "quick")
    monkeypatch.delenv("THESIS_REPRO_WORKERS", raising=False)
    with settings.overriding(THESIS_REPRO_SCALE="paper", THESIS_REPRO_WORKERS=2):
        assert settings.scale() == "paper" and settings.workers() == 2
    assert settings.scale() == "quick" and settings.workers() is None
