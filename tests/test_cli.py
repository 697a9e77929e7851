"""The thesis-repro command: smoke tests of every verb on tiny
dummy chapters, validation tests and benchmarks in a temporary folder; resume of a second
`reproduce` (nothing recomputed, counted); bad input -> one line on stderr, exit code 2."""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from thesis_repro.app.cli import main

CH2 = '''
# %% [markdown]
# # Dummy chapter: one sweep, one figure
# %%
import os
import numpy as np
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.store.records import Store
from thesis_repro.store.sweep import grid, run_sweep
from thesis_repro.store.sweep import demo_unit
SCALE = scale_from_env()
res = run_sweep(demo_unit, grid(seed=range(3), n=4), name="dummy", store=Store())
res.raise_on_failure()
print("COMPUTED", res.computed, "CACHED", res.cached)
with open(os.path.join(os.environ["THESIS_REPRO_RESULTS"], "computed.log"), "a") as fh:
    fh.write(f"{res.computed}\\n")
# %%
w = np.concatenate([r["eigenvalues"] for r in res.records])
fig, ax = new_figure()
ax.plot(w)
save_figure(fig, "fig_2_1", {"w": w}, {"N": 4, "samples": 3, "scale": SCALE})
'''

CH5 = '''
# %%
from thesis_repro.app.report import describe_claim, load_summary
print(describe_claim(load_summary(), "C1"))
'''

VALIDATION = '''
from thesis_repro.app.report import record_claim

def test_C1_dummy_order():
    order = 3.0
    record_claim("C1", measured={"order": order}, tolerance="|order - 3| < 0.1",
                 verdict="reproduced", figures=["fig_2_1"])
    assert abs(order - 3) < 0.1

def test_zero_modes_dummy():
    """C21: J e_x = 0 (dummy, no record_claim: verdict from pytest)."""
    assert True
'''

BENCH = '''
def test_sum_bench(benchmark):
    benchmark.extra_info["n"] = 100
    benchmark(sum, range(100))
'''


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("proj")
    for d, files in {"chapters": {"ch2_dummy.py": CH2, "ch5_dummy.py": CH5},
                     "validation": {"test_dummy_claims.py": VALIDATION},
                     "benchmarks": {"test_b.py": BENCH}}.items():
        (root / d).mkdir()
        for name, text in files.items():
            (root / d / name).write_text(textwrap.dedent(text))
    return root


def _args(project, *extra):
    return list(extra) + ["--results", str(project / "results"), "--figures",
                          str(project / "figures")]


@pytest.fixture(scope="module", autouse=True)
def frozen_package(tmp_path_factory):
    """Other work may edit thesis_repro/*.py while these tests run; the validation digest of the
    dummy project then hashes a fixed (empty) package folder so the reuse test is deterministic
    (test_source_digest checks the real digest's sensitivity)."""
    import thesis_repro.app.cli as cli
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cli, "PACKAGE_DIR", tmp_path_factory.mktemp("frozen_pkg"))
        yield


@pytest.fixture(scope="module")
def reproduced(project):
    rc = main(_args(project, "reproduce", "--chapters", str(project / "chapters"),
                    "--validation", str(project / "validation"), "--workers", "2"))
    return rc


def test_source_digest(project, tmp_path):
    from thesis_repro.app.cli import source_digest
    v = tmp_path / "validation"
    v.mkdir()
    (v / "test_a.py").write_text("def test_C1(): pass\n")
    d1 = source_digest(v, "quick", package_dir=tmp_path)
    assert d1 == source_digest(v, "quick", package_dir=tmp_path)
    assert d1 != source_digest(v, "paper", package_dir=tmp_path)
    (v / "test_a.py").write_text("def test_C1(): assert 1\n")
    assert d1 != source_digest(v, "quick", package_dir=tmp_path)
    d2 = source_digest(v, "quick", package_dir=tmp_path)
    (tmp_path / "kernel.py").write_text("x = 1\n")       # a package source changed
    assert d2 != source_digest(v, "quick", package_dir=tmp_path)


def test_reproduce(project, reproduced):
    assert reproduced == 0
    fig = project / "figures"
    for ext in ("png", "pdf", "csv"):
        assert (fig / f"fig_2_1.{ext}").exists()
    assert (fig / "ch2_dummy.ipynb").exists() and (fig / "ch5_dummy.ipynb").exists()
    md = (fig / "report.md").read_text()
    assert "| C1 |" in md and "reproduced" in md and "order = 3" in md and "(fig_2_1.png)" in md
    # C21 has no record_claim: its verdict comes from pytest's outcome of the docstring-named test
    assert "| C21 |" in md and "test_zero_modes_dummy: passed" in md
    assert "not yet computed" in md                      # C2..C20 have no tests here
    html = (fig / "report.html").read_text()
    assert "<table>" in html and "fig_2_1.png" in html
    assert "ch2_dummy.html" in (fig / "index.html").read_text()     # the HTML book
    summary = json.loads((project / "results" / "_validation" / "summary.json").read_text())
    assert summary["claims"]["C21"]["verdict"] == "PASS"
    # ch5 ran after the validation and printed the stored verdict
    import nbformat
    nb = nbformat.read(str(fig / "ch5_dummy.ipynb"), 4)
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "verdict: reproduced" in text and "order = 3" in text
    assert (project / "results" / "computed.log").read_text().split() == ["3"]


def test_second_reproduce_recomputes_nothing(project, reproduced, capsys):
    log = project / "results" / "computed.log"
    n_runs = len(log.read_text().split())
    rc = main(_args(project, "reproduce", "--chapters", str(project / "chapters"),
                    "--validation", str(project / "validation")))
    out = capsys.readouterr().out
    # unchanged chapter: not executed at all; unchanged sources: verdicts reused
    assert rc == 0 and "verdicts reused" in out and "ch2_dummy: unchanged since" in out
    assert len(log.read_text().split()) == n_runs
    # forced re-execution: the chapter runs, but its 3 units come from the store
    rc = main(_args(project, "reproduce", "--rerun", "--chapters", str(project / "chapters"),
                    "--validation", str(project / "validation")))
    entries = log.read_text().split()
    assert rc == 0 and entries[0] == "3" and entries[-1] == "0" and len(entries) == n_runs + 1
    # a deleted figure makes its chapter run again
    (project / "figures" / "fig_2_1.pdf").unlink()
    capsys.readouterr()
    assert main(_args(project, "reproduce", "--no-validate", "--only", "ch2", "--chapters",
                      str(project / "chapters"))) == 0
    assert "ch2_dummy: unchanged" not in capsys.readouterr().out
    assert (project / "figures" / "fig_2_1.pdf").exists()


def test_figures_from_store_only(project, reproduced, tmp_path, capsys):
    (project / "figures" / "fig_2_1.png").unlink()
    rc = main(_args(project, "figures", "--chapters", str(project / "chapters")))
    assert rc == 0 and (project / "figures" / "fig_2_1.png").exists()
    assert (project / "results" / "computed.log").read_text().split()[-1] == "0"
    # with an empty store the chapter cannot compute: it fails and says why
    capsys.readouterr()
    rc = main(["figures", "--chapters", str(project / "chapters"), "--only", "ch2",
               "--results", str(tmp_path / "empty"), "--figures", str(tmp_path / "f")])
    out = capsys.readouterr().out
    assert rc == 1 and "NotComputedError" in out


def test_validate_table(project, reproduced, capsys):
    rc = main(_args(project, "validate", "--validation", str(project / "validation"),
                    "--only", "C21"))
    out = capsys.readouterr().out
    assert rc == 0 and "C21" in out and "PASS" in out
    assert "C1 " not in out.split("validation took")[0].split("\n", 1)[1]  # only C21 listed


def test_partial_validate_keeps_full_verdicts(project, reproduced, capsys):
    """A partial validate (-k) goes to partial.json; the full verdicts, which a later reproduce
    reuses and reports, are untouched."""
    vsum = project / "results" / "_validation" / "summary.json"
    before = vsum.read_text()
    rc = main(_args(project, "validate", "--validation", str(project / "validation"),
                    "-k", "zero_modes"))
    out = capsys.readouterr().out
    assert rc == 0 and "partial run" in out and vsum.read_text() == before
    assert json.loads((vsum.parent / "partial.json").read_text())["keyword"] == "zero_modes"
    rc = main(_args(project, "reproduce", "--chapters", str(project / "chapters"),
                    "--validation", str(project / "validation")))
    out = capsys.readouterr().out
    assert rc == 0 and "verdicts reused" in out
    md = (project / "figures" / "report.md").read_text()
    assert "| C1 |" in md and "reproduced" in md


def test_timeout_names_chapter_and_limit(tmp_path, capsys):
    ch = tmp_path / "chapters"
    ch.mkdir()
    (ch / "ch2_sleepy.py").write_text("# %%\nimport time\ntime.sleep(120)\n")
    rc = main(["notebook", "ch2", "--chapters", str(ch), "--timeout", "4", "--figures",
               str(tmp_path / "fig"), "--results", str(tmp_path / "res")])
    out = capsys.readouterr().out
    assert rc == 1 and "ch2_sleepy exceeded the time limit of 4 s (--timeout)" in out, out
    assert "----" not in out


def test_notebook(project, tmp_path, capsys):
    out_nb = tmp_path / "nb.ipynb"
    rc = main(_args(project, "notebook", "ch2", "--chapters", str(project / "chapters"),
                    "--out", str(out_nb)))
    assert rc == 0 and out_nb.exists()
    import nbformat
    nb = nbformat.read(str(out_nb), 4)
    assert any("COMPUTED" in o.get("text", "") for c in nb.cells if c.cell_type == "code"
               for o in c.outputs)


def test_bench(project, capsys):
    rc = main(["bench", "--benchmarks", str(project / "benchmarks"), "--results",
               str(project / "results")])
    out = capsys.readouterr().out
    assert rc == 0 and "test_sum_bench" in out and "n=100" in out


def test_report_and_results(project, reproduced, capsys):
    assert main(_args(project, "report")) == 0
    assert main(["results", "--verify", "--results", str(project / "results")]) == 0
    out = capsys.readouterr().out
    assert "dummy" in out and " 3 " in out


@pytest.mark.parametrize("verb", ["reproduce", "figures", "validate", "bench", "notebook",
                                  "report", "results"])
def test_help_has_examples(verb, capsys):
    with pytest.raises(SystemExit) as e:
        main([verb, "--help"])
    assert e.value.code == 0 and "examples:" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    [],
    ["frobnicate"],
    ["reproduce", "--scale", "huge"],
    ["reproduce", "--workers", "0"],
    ["reproduce", "--workers", "many"],
    ["reproduce", "--only", "ch99"],
    ["reproduce", "--chapters", "/nonexistent/chapters"],
    ["notebook", "appZ"],
    ["notebook"],
    ["validate", "--only", "C99"],
    ["report", "--results", "/nonexistent/results"],
    ["figures", "--timeout", "-1"],
])
def test_bad_input_exit_2_one_line(project, argv, capsys):
    full = argv + (["--chapters", str(project / "chapters")]
                   if argv and argv[0] in ("reproduce", "notebook") and "--chapters" not in argv
                   and argv != ["notebook"] else [])
    assert main(full) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("thesis-repro: error:"), err


def test_console_script_bad_input_no_traceback(project):
    """The installed entry point: exit code 2, one line, no traceback."""
    exe = Path(sys.executable).with_name("thesis-repro")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "thesis_repro.app.cli"]
    p = subprocess.run(cmd + ["reproduce", "--only", "nope", "--chapters",
                              str(project / "chapters")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0 and "no chapter named 'nope'" in p.stderr


def test_sigterm_stops_cleanly(tmp_path):
    """A batch scheduler's SIGTERM: exit code 130, a one-line message, the kernel is gone."""
    import signal
    import time
    ch = tmp_path / "chapters"
    ch.mkdir()
    flag = tmp_path / "kernel.pid"
    (ch / "ch2_slow.py").write_text(textwrap.dedent(f'''
        # %%
        import os, time
        open({str(flag)!r}, "w").write(str(os.getpid()))
        time.sleep(300)
    '''))
    exe = Path(sys.executable).with_name("thesis-repro")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "thesis_repro.app.cli"]
    p = subprocess.Popen(cmd + ["notebook", "ch2", "--chapters", str(ch), "--results",
                                str(tmp_path / "r"), "--figures", str(tmp_path / "f")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while not (flag.exists() and flag.read_text()) and time.monotonic() - t0 < 120:
        time.sleep(0.1)
    kernel_pid = int(flag.read_text())
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "thesis-repro: interrupted" in err
    for _ in range(100):                 # the kernel is shut down with the command
        try:
            os.kill(kernel_pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(kernel_pid, signal.SIGKILL)
        pytest.fail("kernel still alive 10 s after the command exited")
