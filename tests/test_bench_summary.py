"""thesis_repro.app.bench (`thesis-repro bench`): the summariser on a small synthetic
pytest-benchmark JSON (no real benchmarking): stage table, time per operation, cost-exponent fit,
alternatives as ratios with their accuracy, Markdown, the CLI's --json/--markdown path and its
one-line errors, and the memory probe."""
import json

import numpy as np
import pytest

from thesis_repro.app import bench
from thesis_repro.app.cli import main

SIZES = [256, 1024, 4096, 16384]


def _bm(name, params, median, extra=None, rounds=3):
    return {"group": None, "name": name, "fullname": f"tests/benchmarks/x.py::{name}",
            "params": params, "param": None, "extra_info": extra or {}, "options": {},
            "stats": {"min": median, "max": median, "mean": median, "stddev": 0.0,
                      "rounds": rounds, "median": median, "iterations": 1}}


def synthetic():
    bms = []
    for n in SIZES:
        # t = 1e-9 N^2 exactly: the fit must return a = 2
        bms.append(_bm(f"test_stage_quad[{n}]", {"n": n}, 1e-9 * n**2,
                       {"stage": "quadratic stage", "N": n, "ops": 1, "peak_MiB": n / 1024}))
        # 10 operations per round, t_round = 10 * 2e-8 N: per op 2e-8 N, a = 1
        bms.append(_bm(f"test_stage_lin[{n}]", {"n": n}, 10 * 2e-8 * n,
                       {"stage": "linear stage", "N": n, "ops": 10}))
    bms.append(_bm("test_stage_cubic_once[1024]", {"n": 1024}, 5.0,
                   {"stage": "single size", "N": 1024}))
    for method, t, diff in (("sparse_direct", 0.01, 0.0), ("eigen_expansion", 1.5, 3e-15)):
        bms.append(_bm(f"test_bench_gna[{method}-128]", {"method": method, "n": 128}, t,
                       {"N": 128, "rel_diff_vs_direct": diff, "G_NA": -0.1}))
    return {"machine_info": {"cpu": {"brand_raw": "Synthetic CPU", "count": 2},
                             "python_version": "3.x"},
            "benchmarks": bms, "datetime": "2026-12-14T00:00:00", "version": "4.0.0"}


def test_fit_exponent_exact():
    n = np.array(SIZES, float)
    f = bench.fit_exponent(n, 3e-7 * n**2)
    # log-log least squares of exact power-law data: only round-off of log/exp (~1e-15)
    assert abs(f["exponent"] - 2.0) < 1e-12
    assert abs(f["prefactor"] / 3e-7 - 1) < 1e-10
    assert [p[0] for p in f["points"]] == SIZES
    with pytest.raises(ValueError, match="two distinct sizes"):
        bench.fit_exponent([256, 256], [1.0, 2.0])
    with pytest.raises(ValueError, match="> 0"):
        bench.fit_exponent([256, 1024], [1.0, -2.0])


def test_summary_tables():
    s = bench.summarise(synthetic())
    exps = {e["series"]: e for e in s["exponents"]}
    assert abs(exps["quadratic stage"]["exponent"] - 2.0) < 1e-12   # round-off only
    assert abs(exps["linear stage"]["exponent"] - 1.0) < 1e-12
    assert "single size" not in exps                                 # one size: no fit
    lin = s["stages"]["linear stage"][1024]
    assert lin.seconds == pytest.approx(2e-8 * 1024, rel=1e-14)     # median / ops
    assert s["stages"]["quadratic stage"][4096].peak_MiB == 4.0
    (cmp,) = s["comparisons"]
    assert cmp["alternative"] == "method" and cmp["fixed"] == {"n": "128"}
    rows = {r["value"]: r for r in cmp["rows"]}
    assert rows["sparse_direct"]["ratio"] == 1.0
    assert rows["eigen_expansion"]["ratio"] == pytest.approx(150.0, rel=1e-14)
    assert rows["eigen_expansion"]["accuracy"]["rel_diff_vs_direct"] == 3e-15

    md = bench.format_markdown(s, {"cpu": "Test CPU", "nproc": 2, "load_before": (1.0, 2.0, 3.0),
                                   "date": "2026-12-14 12:00 UTC"})
    assert "| stage | N = 256 | N = 1024 | N = 4096 | N = 16384 | exponent a |" in md
    assert "| quadratic stage | 65.5 µs / 0.25 MiB | 1.05 ms / 1 MiB |" in md  # 1e-9 * 256^2
    assert "| single size | — | 5 s | — | — | — |" in md
    assert "Test CPU" in md and "nproc = 2" in md and "1.00, 2.00, 3.00" in md
    assert "| test_bench_gna | n=128 | method=eigen_expansion | 1.5 s | 150 |" in md
    txt = bench.format_text(s)
    assert "a = 2.000" in txt and "test_stage_quad[256]" in txt


def test_cli_json_markdown(tmp_path, capsys):
    j = tmp_path / "b.json"
    j.write_text(json.dumps(synthetic()))
    md = tmp_path / "out" / "bench.md"
    assert main(["bench", "--json", str(j), "--markdown", str(md)]) == 0
    out = capsys.readouterr().out
    assert "quadratic stage" in out and "a = 2.000" in out
    text = md.read_text()
    assert "exponent a" in text and "Synthetic CPU" in text and "2026-12-14T00:00:00" in text


@pytest.mark.parametrize("content", [None, "not json", '{"benchmarks": 3}'])
def test_cli_bad_json_exit_2(tmp_path, capsys, content):
    j = tmp_path / "b.json"
    if content is not None:
        j.write_text(content)
    assert main(["bench", "--json", str(j)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("thesis-repro: error:"), err


def test_measure_peak_memory():
    nbytes = 64 * 2**20
    out, info = bench.measure_peak_memory(lambda: float(np.ones(nbytes // 8).sum()))
    assert out == nbytes // 8
    # numpy registers its data allocations with tracemalloc: the 64 MiB array is traced
    # (plus a few KiB of Python objects)
    assert 64 <= info["traced_peak_MiB"] < 65
    assert info["peak_MiB"] >= info["traced_peak_MiB"]
    assert info["rss_hwm_MiB"] > 0 and info["rss_method"] in ("VmHWM reset", "ru_maxrss")


def test_cli_runs_suite_with_cpu_timer(tmp_path, capsys):
    """`bench --cpu-time` runs pytest-benchmark with time.process_time and says so."""
    bdir = tmp_path / "benchmarks"
    bdir.mkdir()
    (bdir / "test_tiny.py").write_text(
        "def test_tiny_stage(benchmark):\n"
        "    benchmark.extra_info.update(stage='tiny', N=8)\n"
        "    benchmark(sum, range(8))\n")
    md = tmp_path / "bench.md"
    assert main(["bench", "--benchmarks", str(bdir), "--cpu-time", "--results",
                 str(tmp_path / "results"), "--markdown", str(md)]) == 0
    data = json.loads((tmp_path / "results" / "_bench" / "benchmark.json").read_text())
    assert data["benchmarks"][0]["options"]["timer"] == "process_time"
    text = md.read_text()
    assert "timer process_time" in text and "| tiny |" in text and "load average" in text
