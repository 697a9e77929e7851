"""Summary of the benchmark suite (the ``thesis-repro bench`` verb).

Reads the JSON written by pytest-benchmark (``--benchmark-json``) and builds

* a **stage table**: every benchmark that records ``extra_info["stage"]`` and a size ``N``
  (tests/benchmarks/test_stages.py), as stage x N -> median time per operation and peak memory;
* **cost exponents**: for every series of one benchmark (same stage, or same test function with
  the same non-size parameters) measured at two or more sizes, the least-squares slope ``a`` of
  log t = a log N + c over all its points (the points are listed next to it);
* **comparisons**: benchmarks of one test function that differ only in an *alternative*
  parameter (``method``, ``solver``, ``what``, ``relaxer``, ``increment``, ``dt``) at the same
  size, as the time ratio to the fastest alternative, next to the accuracy each one recorded
  in ``extra_info`` (keys naming a difference, residual, error, convergence, order, ratio);
* a table of **all benchmarks** (median, rounds, memory, extra info).

:func:`measure_peak_memory` is the memory probe the stage benchmarks use.

Times are medians over the benchmark's rounds, divided by ``extra_info["ops"]`` when a
benchmark times several operations per round (e.g. 10 Verlet steps).  Memory: ``peak_MiB`` =
max(tracemalloc peak, rise of the resident-set high-water mark VmHWM over the resident set
before the call); ``rss_hwm_MiB`` = the whole process's VmHWM during the call (interpreter,
libraries and cached packings included), i.e. what a worker running that unit alone would need
at most, up to what other stages left resident.
"""
from __future__ import annotations

import gc
import json
import math
import os
import re
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SIZE_KEYS = ("n", "N")
ALT_KEYS = ("method", "solver", "what", "relaxer", "increment", "dt")
ACCURACY_PATTERN = re.compile(r"diff|resid|err|converged|dq|dsigma|order|ratio|lambda|^g$|^G",
                              re.IGNORECASE)
MEMORY_KEYS = ("peak_MiB", "traced_peak_MiB", "rss_delta_MiB", "rss_hwm_MiB")


# --------------------------------------------------------------------------------------------
# memory probe
# --------------------------------------------------------------------------------------------
def _status_kib(key: str) -> float | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return float(line.split()[1])
    except OSError:
        return None
    return None


def _reset_hwm() -> bool:
    """Reset the peak resident set (VmHWM) of this process (Linux >= 4.0); False if impossible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def measure_peak_memory(fn, *args, **kw) -> tuple[object, dict]:
    """Run ``fn(*args, **kw)`` once and measure its peak memory.

    Parameters
    ----------
    fn : callable
        The stage to measure.
    *args, **kw
        Its arguments.

    Returns
    -------
    result : object
        What ``fn`` returned.
    info : dict
        traced_peak_MiB : peak of Python/numpy allocations traced by :mod:`tracemalloc` [MiB]
        (numba's NRT and C libraries such as SuperLU allocate outside it);
        rss_delta_MiB : rise of the resident-set high-water mark over the resident set before
        the call [MiB] (VmHWM reset through /proc/self/clear_refs; catches every allocator,
        misses memory reused from the allocator's free lists);
        rss_hwm_MiB : the process's resident-set high-water mark during the call [MiB];
        peak_MiB : max(traced_peak_MiB, rss_delta_MiB), the stage's own peak;
        rss_method : "VmHWM reset" or "ru_maxrss" (fallback: only a new process maximum shows).
    """
    import resource
    gc.collect()
    rss0 = _status_kib("VmRSS")
    reset = _reset_hwm()
    ru0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    try:
        out = fn(*args, **kw)
    finally:
        _, traced = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    if reset and rss0 is not None:
        hwm = _status_kib("VmHWM") or float("nan")
        delta = hwm - rss0
        how = "VmHWM reset"
    else:  # ru_maxrss is the process maximum [KiB on Linux]: only a new maximum shows
        hwm = float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
        delta = hwm - ru0
        how = "ru_maxrss"
    info = dict(traced_peak_MiB=traced / 2**20, rss_delta_MiB=max(delta, 0.0) / 1024,
                rss_hwm_MiB=hwm / 1024, rss_method=how)
    info["peak_MiB"] = max(info["traced_peak_MiB"], info["rss_delta_MiB"])
    return out, info


# --------------------------------------------------------------------------------------------
# parsing
# --------------------------------------------------------------------------------------------
@dataclass
class Record:
    """One benchmark of the JSON: ``seconds`` = median / ops [s].

    Attributes
    ----------
    name, fullname : str
        Test name (with parameters) and node id.
    params : dict
        pytest parameters of the test.
    size : int or None
        System size N, when the test is parametrised by it.
    seconds : float
        Time per operation [s].
    median, stddev : float
        Of the rounds [s].
    rounds : int
        Rounds timed.
    ops : float
        Operations per round.
    stage : str or None
        Pipeline stage (``extra_info["stage"]``).
    extra : dict
        ``extra_info`` (accuracy reached, peak memory, ...).
    group : str or None
        pytest-benchmark group.
    options : dict
        pytest-benchmark options (timer, min_rounds, ...).
    """

    name: str
    fullname: str
    params: dict
    size: int | None
    seconds: float
    median: float
    stddev: float
    rounds: int
    ops: float
    stage: str | None
    extra: dict = field(default_factory=dict)
    group: str | None = None
    options: dict = field(default_factory=dict)

    @property
    def function(self) -> str:
        """Test function name (without the parameters)."""
        return self.name.split("[")[0]

    @property
    def peak_MiB(self) -> float | None:
        """Peak memory of the stage [MiB], or None when not measured."""
        v = self.extra.get("peak_MiB")
        return float(v) if isinstance(v, (int, float)) else None


def _size(params: dict, extra: dict):
    for src in (extra, params):
        for k in SIZE_KEYS:
            v = src.get(k)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
                return int(v)
    return None


def load(data) -> list[Record]:
    """Records of a pytest-benchmark JSON (path, JSON text already parsed to a dict).

    Parameters
    ----------
    data : str, Path or dict
        JSON file or its parsed content.

    Returns
    -------
    list of Record
    """
    if isinstance(data, (str, Path)):
        data = json.loads(Path(data).read_text())
    if not isinstance(data, dict) or not isinstance(data.get("benchmarks"), list):
        raise ValueError("data must be a pytest-benchmark JSON object with a 'benchmarks' list")
    out = []
    for bm in data["benchmarks"]:
        st = bm.get("stats") or {}
        extra = dict(bm.get("extra_info") or {})
        params = dict(bm.get("params") or {})
        ops = extra.get("ops", 1)
        ops = float(ops) if isinstance(ops, (int, float)) and ops > 0 else 1.0
        med = float(st.get("median", float("nan")))
        out.append(Record(
            name=bm.get("name", "?"), fullname=bm.get("fullname", bm.get("name", "?")),
            params=params, size=_size(params, extra), seconds=med / ops, median=med,
            stddev=float(st.get("stddev", float("nan"))), rounds=int(st.get("rounds", 0)),
            ops=ops, stage=extra.get("stage"), extra=extra, group=bm.get("group"),
            options=dict(bm.get("options") or {})))
    return out


# --------------------------------------------------------------------------------------------
# analysis
# --------------------------------------------------------------------------------------------
def fit_exponent(sizes, seconds) -> dict:
    """Least-squares fit log t = a log N + c.

    Parameters
    ----------
    sizes : sequence of int
        System sizes N (> 0), at least two distinct.
    seconds : sequence of float
        Times (> 0) [s].

    Returns
    -------
    dict
        ``exponent`` = a, ``prefactor`` = e^c [s], ``points`` = [(N, t), ...] sorted by N,
        ``rms_log`` = rms residual of the fit in ln t.
    """
    n = np.asarray(sizes, float)
    t = np.asarray(seconds, float)
    if n.shape != t.shape or n.ndim != 1:
        raise ValueError("sizes and seconds must be 1-d sequences of equal length")
    if np.any(~np.isfinite(n)) or np.any(n <= 0) or np.any(~np.isfinite(t)) or np.any(t <= 0):
        raise ValueError("sizes and seconds must be finite and > 0")
    if np.unique(n).size < 2:
        raise ValueError(f"need at least two distinct sizes, got {sorted(set(n.tolist()))}")
    A = np.stack([np.log(n), np.ones_like(n)], axis=1)
    (a, c), *_ = np.linalg.lstsq(A, np.log(t), rcond=None)
    r = np.log(t) - A @ np.array([a, c])
    o = np.argsort(n)
    return dict(exponent=float(a), prefactor=float(math.exp(c)),
                points=[(int(n[i]), float(t[i])) for i in o],
                rms_log=float(np.sqrt(np.mean(r**2))))


def _fmt_params(params: dict, drop=()) -> str:
    return ", ".join(f"{k}={v}" for k, v in params.items() if k not in drop)


def series_key(r: Record) -> str:
    """Stage name, or test function [non-size parameters].

    Parameters
    ----------
    r : Record
        One benchmark.

    Returns
    -------
    str
    """
    if r.stage:
        return str(r.stage)
    rest = _fmt_params(r.params, SIZE_KEYS)
    return f"{r.function}[{rest}]" if rest else r.function


def exponents(records) -> list[dict]:
    """Cost exponent of every series measured at >= 2 sizes (see :func:`fit_exponent`).

    Parameters
    ----------
    records : list of Record
        Benchmarks (:func:`load`).

    Returns
    -------
    list of dict
        One fit per series, with its ``series`` key.
    """
    groups: dict[str, list[Record]] = {}
    for r in records:
        if r.size is not None and np.isfinite(r.seconds) and r.seconds > 0:
            groups.setdefault(series_key(r), []).append(r)
    out = []
    for key, rs in groups.items():
        if len({r.size for r in rs}) < 2:
            continue
        f = fit_exponent([r.size for r in rs], [r.seconds for r in rs])
        f["series"] = key
        out.append(f)
    return out


def accuracy(extra: dict) -> dict:
    """The extra_info entries that state an accuracy or a convergence.

    Parameters
    ----------
    extra : dict
        A benchmark's ``extra_info``.

    Returns
    -------
    dict
    """
    return {k: v for k, v in extra.items()
            if ACCURACY_PATTERN.search(k) and k not in MEMORY_KEYS and k != "ops"}


def comparisons(records) -> list[dict]:
    """Side-by-side alternatives: same test function and all other parameters, differing in one
    parameter of :data:`ALT_KEYS`.  Each row: value, seconds, ratio to the fastest, accuracy.

    Parameters
    ----------
    records : list of Record
        Benchmarks (:func:`load`).

    Returns
    -------
    list of dict
    """
    out = []
    for key in ALT_KEYS:
        groups: dict[tuple, list[Record]] = {}
        for r in records:
            if key not in r.params:
                continue
            fixed = tuple(sorted((k, str(v)) for k, v in r.params.items() if k != key))
            groups.setdefault((r.function, fixed), []).append(r)
        for (fn, fixed), rs in groups.items():
            if len({str(r.params[key]) for r in rs}) < 2:
                continue
            best = min(r.seconds for r in rs)
            rows = [dict(value=r.params[key], seconds=r.seconds,
                         ratio=r.seconds / best if best > 0 else float("nan"),
                         accuracy=accuracy(r.extra), name=r.name)
                    for r in sorted(rs, key=lambda r: r.seconds)]
            out.append(dict(function=fn, fixed=dict(fixed), alternative=key, rows=rows))
    return out


def stage_table(records) -> dict:
    """{stage: {N: Record}} of the stage benchmarks (``extra_info["stage"]`` set).

    Parameters
    ----------
    records : list of Record
        Benchmarks (:func:`load`).

    Returns
    -------
    dict
    """
    tab: dict[str, dict[int, Record]] = {}
    for r in records:
        if r.stage and r.size is not None:
            tab.setdefault(str(r.stage), {})[r.size] = r
    return tab


def summarise(data) -> dict:
    """Everything above from a pytest-benchmark JSON (path or parsed dict).

    Parameters
    ----------
    data : str, Path or dict
        JSON file or its parsed content.

    Returns
    -------
    dict
        ``records``, ``stages``, ``exponents``, ``comparisons``, ``machine``, ``datetime``.
    """
    raw = json.loads(Path(data).read_text()) if isinstance(data, (str, Path)) else data
    recs = load(raw)
    return dict(records=recs, stages=stage_table(recs), exponents=exponents(recs),
                comparisons=comparisons(recs), machine=raw.get("machine_info") or {},
                datetime=raw.get("datetime"))


# --------------------------------------------------------------------------------------------
# formatting
# --------------------------------------------------------------------------------------------
def fmt_time(s) -> str:
    """A duration with its SI prefix, 3 significant digits ("n/a" for None or non-finite).

    Parameters
    ----------
    s : float or None
        Duration [s].

    Returns
    -------
    str
    """
    if s is None or not np.isfinite(s):
        return "n/a"
    if s < 1e-6:
        return f"{s * 1e9:.3g} ns"
    if s < 1e-3:
        return f"{s * 1e6:.3g} µs"
    if s < 1:
        return f"{s * 1e3:.3g} ms"
    return f"{s:.3g} s"


def _fmt_val(v) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        if len(v) > 6:
            return f"[{len(v)} values]"
        return "[" + ", ".join(_fmt_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt_val(x)}" for k, x in v.items()) + "}"
    return str(v)


def fmt_extra(extra: dict, drop=()) -> str:
    """``key=value`` text of a benchmark's extra_info.

    Parameters
    ----------
    extra : dict
        A benchmark's ``extra_info``.
    drop : iterable of str
        Keys left out.

    Returns
    -------
    str
    """
    return ", ".join(f"{k}={_fmt_val(v)}" for k, v in extra.items() if k not in drop)


def _mem(r: Record) -> str:
    p = r.peak_MiB
    return "" if p is None else f"{p:.3g} MiB"


def machine_description() -> dict:
    """nproc, CPU model, load averages and UTC date of this machine (for the README).

    Returns
    -------
    dict
    """
    model = None
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return dict(nproc=os.cpu_count(), cpu=model, load=load,
                date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))


def _stage_extra(r: Record) -> str:
    drop = {"stage", "N", "ops"} | set(MEMORY_KEYS) | {"rss_method"}
    return fmt_extra(r.extra, drop)


def format_text(summary: dict) -> str:
    """Plain-text summary for the terminal.

    Parameters
    ----------
    summary : dict
        From :func:`summarise`.

    Returns
    -------
    str
    """
    lines = [f"{'benchmark':<48} {'median [s]':>12} {'stddev [s]':>12} {'rounds':>6} "
             f"{'peak':>10}  extra"]
    for r in summary["records"]:
        lines.append(f"{r.name[:48]:<48} {r.median:>12.4g} {r.stddev:>12.3g} {r.rounds:>6} "
                     f"{_mem(r):>10}  {fmt_extra(r.extra, MEMORY_KEYS + ('rss_method',))}")
    if summary["exponents"]:
        lines += ["", "cost exponents (least squares of log t vs log N):"]
        for e in summary["exponents"]:
            pts = ", ".join(f"{n}:{fmt_time(t)}" for n, t in e["points"])
            lines.append(f"  {e['series'][:60]:<60} a = {e['exponent']:.3f}   ({pts})")
    if summary["comparisons"]:
        lines += ["", "alternatives (time ratio to the fastest, accuracy recorded):"]
        for c in summary["comparisons"]:
            fixed = f" [{_fmt_params(c['fixed'])}]" if c["fixed"] else ""
            lines.append(f"  {c['function']}{fixed} by {c['alternative']}:")
            for row in c["rows"]:
                lines.append(f"    {str(row['value']):<16} {fmt_time(row['seconds']):>10} "
                             f"x{row['ratio']:<8.3g} {fmt_extra(row['accuracy'])}")
    return "\n".join(lines)


def _md_escape(s: str) -> str:
    return str(s).replace("|", "\\|")


def format_markdown(summary: dict, machine: dict | None = None, title: str = "Benchmarks") -> str:
    """Markdown for the README: stage table (time per operation and peak memory at each N, fitted
    exponent), alternatives, all benchmarks, and the machine it ran on.

    Parameters
    ----------
    summary : dict
        From :func:`summarise`.
    machine : dict, optional
        :func:`machine_description` of the machine that ran the benchmarks.
    title : str
        Heading.

    Returns
    -------
    str
    """
    out = [f"## {title}", ""]
    m = machine or {}
    mi = summary.get("machine") or {}
    cpu = m.get("cpu") or (mi.get("cpu") or {}).get("brand_raw")
    nproc = m.get("nproc") or (mi.get("cpu") or {}).get("count")
    desc = [f"CPU: {cpu}" if cpu else None, f"nproc = {nproc}" if nproc else None]
    if m.get("load_before") is not None:
        desc.append("load average (1, 5, 15 min) before: "
                    + ", ".join(f"{x:.2f}" for x in m["load_before"]))
    if m.get("load_after") is not None:
        desc.append("after: " + ", ".join(f"{x:.2f}" for x in m["load_after"]))
    date = m.get("date") or summary.get("datetime")
    if date:
        desc.append(f"date {date}")
    if mi.get("python_version"):
        desc.append(f"Python {mi['python_version']}")
    timers = sorted({str((r.options or {}).get("timer")) for r in summary["records"]
                     if (r.options or {}).get("timer")})
    if timers:
        desc.append("timer " + ", ".join(timers))
    out += ["Measured on: " + "; ".join(d for d in desc if d) + ".", ""]
    exps = {e["series"]: e for e in summary["exponents"]}
    stages = summary["stages"]
    if stages:
        sizes = sorted({n for row in stages.values() for n in row})
        out += ["Median time per operation and peak memory of the stage itself "
                "(max of tracemalloc peak and resident-set rise; `rss_hwm` = the process's "
                "resident high-water mark during the call). Exponent a: least-squares fit "
                "t ∝ N^a over the sizes shown.", ""]
        out.append("| stage | " + " | ".join(f"N = {n}" for n in sizes) + " | exponent a |")
        out.append("|---|" + "---|" * len(sizes) + "---|")
        for st, row in stages.items():
            cells = []
            for n in sizes:
                r = row.get(n)
                if r is None:
                    cells.append("—")
                    continue
                c = fmt_time(r.seconds)
                if r.peak_MiB is not None:
                    c += f" / {r.peak_MiB:.3g} MiB"
                cells.append(c)
            e = exps.get(st)
            a = f"{e['exponent']:.2f}" if e else "—"
            out.append(f"| {_md_escape(st)} | " + " | ".join(cells) + f" | {a} |")
        out += ["", "Stage details (per N):", "",
                "| stage | N | median per op | rounds × ops | peak [MiB] | rss_hwm [MiB] | "
                "extra info |", "|---|---|---|---|---|---|---|"]
        for st, row in stages.items():
            for n in sorted(row):
                r = row[n]
                hwm = r.extra.get("rss_hwm_MiB")
                out.append(f"| {_md_escape(st)} | {n} | {fmt_time(r.seconds)} | "
                           f"{r.rounds} × {r.ops:g} | "
                           f"{'' if r.peak_MiB is None else f'{r.peak_MiB:.3g}'} | "
                           f"{'' if hwm is None else f'{hwm:.4g}'} | "
                           f"{_md_escape(_stage_extra(r))} |")
        out.append("")
    if summary["exponents"]:
        out += ["Cost exponents (least squares of ln t against ln N; points used):", "",
                "| series | a | rms of ln t | points (N: time) |", "|---|---|---|---|"]
        for e in summary["exponents"]:
            pts = ", ".join(f"{n}: {fmt_time(t)}" for n, t in e["points"])
            out.append(f"| {_md_escape(e['series'])} | {e['exponent']:.3f} | "
                       f"{e['rms_log']:.2g} | {pts} |")
        out.append("")
    if summary["comparisons"]:
        out += ["Alternatives in the same run (time ratio to the fastest; accuracy as recorded):",
                "", "| benchmark | fixed | alternative | median | ratio | accuracy |",
                "|---|---|---|---|---|---|"]
        for c in summary["comparisons"]:
            for row in c["rows"]:
                out.append(f"| {c['function']} | {_md_escape(_fmt_params(c['fixed']))} | "
                           f"{c['alternative']}={_md_escape(row['value'])} | "
                           f"{fmt_time(row['seconds'])} | {row['ratio']:.3g} | "
                           f"{_md_escape(fmt_extra(row['accuracy']))} |")
        out.append("")
    others = [r for r in summary["records"] if not r.stage]
    if others:
        out += ["Other benchmarks:", "", "| benchmark | median | rounds | extra info |",
                "|---|---|---|---|"]
        for r in others:
            out.append(f"| {_md_escape(r.name)} | {fmt_time(r.median)} | {r.rounds} | "
                       f"{_md_escape(fmt_extra(r.extra))} |")
        out.append("")
    return "\n".join(out)
