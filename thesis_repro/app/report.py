"""Validation report: claims C1-C22 with measured numbers, tolerances, verdicts and figures.

Convention for validation tests (how numbers travel from a test to the report)
------------------------------------------------------------------------------
A validation test names its claim in its name (``test_C7_theory_matches_simulation``) or, if
not, in the first line of its docstring.  That alone is enough: the report then shows the
test's pass/fail.  To carry the measured numbers too, the test calls :func:`record_claim`
*before* asserting::

    from thesis_repro.app.report import record_claim

    def test_C7_theory_matches_simulation(scale):
        g_th, g_sim = ..., ...
        rel = abs(g_th - g_sim) / abs(g_sim)
        record_claim("C7", measured={"G_theory": g_th, "G_sim": g_sim, "rel_err": rel},
                     tolerance="rel_err < 1e-3 (finite-difference error of the 1e-6 step)",
                     verdict="reproduced" if rel < 1e-3 else "not reproduced",
                     figures=["fig_3_10"])
        assert rel < 1e-3, f"C7: G theory {g_th} vs simulation {g_sim}"

``record_claim`` appends one JSON line to the file named by the environment variable
``THESIS_REPRO_CLAIMS`` (set by ``thesis-repro validate`` / ``reproduce``) and does nothing
else when it is unset (a plain ``pytest`` run).  Fields of a line: ``claim`` ("C7"), ``measured``
(dict name -> number/str/list, or one number), ``tolerance`` (str or dict), ``verdict`` (free
text, e.g. "reproduced", "not reproduced", "partly reproduced"; None = use pytest's outcome),
``figures`` (figure ids like ``"fig_3_10"``), ``note``, ``test`` (pytest node id, automatic),
``time`` (UTC).  A test may record several lines (e.g. one per k_T/k_N); all are shown.

Verdict of a claim: FAIL if any of its tests failed or errored; otherwise the recorded
verdicts (if any); otherwise PASS if its tests passed; "not run" if they were all skipped;
"not yet computed" if no test names it.

Pytest plugin: ``pytest -p thesis_repro.app.report`` (optionally with ``THESIS_REPRO_ONLY_CLAIMS=C7,C9``
to select the tests of some claims) writes every test's outcome, duration, claim ids
and failure line as JSON to ``THESIS_REPRO_OUTCOMES`` at the end of the session
(``thesis-repro validate`` does this and then :func:`build_summary`, :func:`write_report`).
"""
from __future__ import annotations

import datetime as _dt
import html
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from thesis_repro.kernel import atomic
from thesis_repro.store import settings

# Claims of SPEC §5: id -> (thesis section/figure, statement, figures that show it)
CLAIMS = {
    "C1": ("Sec. 2.4.1", "Velocity Verlet (Eqs. 2.42-2.44): one-step error O(dt^3) for q and O(dt^2) "
           "for q-dot with velocity-dependent forces, O(dt^3) for both with conservative forces; "
           "global orders measured", ["fig_2_1"]),
    "C2": ("Sec. 3.4.1", "D(omega) has a peak at omega ~ omega_R for small k_T/k_N, in the "
           "rotational band (psi^R ~ 1)", ["fig_3_2", "fig_3_3"]),
    "C3": ("Fig. 3.6", "omega_R D(omega) vs omega/omega_R collapses for 0.1 < omega/omega_R < 2, "
           "k_T/k_N <= 1e-2", ["fig_3_6"]),
    "C4": ("Sec. 3.4.1", "Regions I and II: gap for k_T/k_N <= 1e-8, overlap for 1e-6...1e-2, "
           "merged for k_T/k_N >= 1", ["fig_3_2", "fig_3_4"]),
    "C5": ("Sec. 3.4.1", "psi^R ~ 1 at low omega and psi^T ~ 1 at high omega for k_T/k_N < 1e-4",
           ["fig_3_5"]),
    "C6": ("Sec. 3.4.1", "Region II of the DOS almost independent of k_T/k_N for k_T/k_N <= 1e-2",
           ["fig_3_2", "fig_3_7"]),
    "C7": ("Fig. 3.10", "Theory G (Eq. 3.41) equals simulated G (Eq. 3.18)", ["fig_3_10"]),
    "C8": ("Fig. 3.11", "G independent of k_T/k_N for k_T/k_N <= 1e-4 and continuous to the "
           "frictionless value", ["fig_3_11"]),
    "C9": ("Fig. 3.12", "G_NA < 0 for k_T/k_N < 2, ~0 near 2, > 0 above: sign change located",
           ["fig_3_12"]),
    "C10": ("Fig. 3.13", "g_NA^I ~ 0 at k_T/k_N = 1e-8, phi = 0.90: Region II carries the rigidity",
            ["fig_3_13"]),
    "C11": ("Fig. 3.8", "D ~ D_H for k_T/k_N <= 1e-4; they differ for k_T/k_N >= 1", ["fig_3_8"]),
    "C12": ("Footnote 3", "G(phi, k_T/k_N) does not factorize as G0(phi) g(k_T/k_N)", ["fig_3_11"]),
    "C13": ("App. D", "Rattler removal (Z_Th = 2) removes the lowest modes; rattler modes have "
            "p ~ 1/N", ["fig_D_1", "fig_D_2"]),
    "C14": ("Fig. 4.1", "sigma_th (Eq. 4.51) agrees with the simulated stress except at plastic "
            "events", ["fig_4_1"]),
    "C15": ("Fig. 4.2", "sigma(gamma) does not depend on Delta gamma_Th for gamma < 0.08",
            ["fig_4_2"]),
    "C16": ("Fig. 4.3, App. G", "No precursor: lambda_min does not vanish as (gamma_c - gamma)^{1/2}; "
            "it jumps at gamma_c; g has no singularity", ["fig_4_3", "fig_G_1"]),
    "C17": ("Fig. G.2", "gamma_c converges as Delta gamma_Th -> 0 (unchanged below 1e-6)",
            ["fig_G_2"]),
    "C18": ("Fig. F.1", "Err < 3e-16 along the AQS path (harmonic, no projection)", ["fig_F_1"]),
    "C19": ("App. I", "Harmonic Jacobian equals the Hessian to round-off (gamma = 0 and sheared)",
            []),
    "C20": ("Fig. J.1", "Harmonic linear-response G0: theory equals simulation over k_T/k_N and phi",
            ["fig_J_1"]),
    "C21": ("App. A", "Translational zero modes J e_x = J e_y = 0", []),
    "C22": ("Sec. 4.4", "At gamma_c eigenvalues, eigenvectors and g change discontinuously; "
            "contacts created/broken", ["fig_4_4", "fig_4_5", "fig_G_3"]),
}

# Figures of SPEC §4 (names without extension)
FIGURES = (["fig_2_1"] + [f"fig_3_{i}" for i in range(2, 14)] + [f"fig_4_{i}" for i in range(1, 10)]
           + ["fig_D_1", "fig_D_2", "fig_F_1", "fig_G_1", "fig_G_2", "fig_G_3", "fig_J_1"])

_CLAIM_RE = re.compile(r"(?<![A-Za-z0-9])C(\d{1,2})(?![0-9])")


def claim_ids(text: str) -> list[str]:
    """Claim ids C1..C22 mentioned in ``text`` (in order, unique).

    Parameters
    ----------
    text : str
        Test docstring or node id.

    Returns
    -------
    list of str
    """
    out = []
    for m in _CLAIM_RE.finditer(text or ""):
        cid = f"C{int(m.group(1))}"
        if cid in CLAIMS and cid not in out:
            out.append(cid)
    return out


def _jsonable(x):
    if x is None or isinstance(x, (bool, str, int)):
        return x
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else str(x)
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return str(x)


def record_claim(claim_id: str, *, measured, tolerance, verdict: str | None = None,
                 figures=(), note: str = "", test: str | None = None,
                 headline: str | None = None, thesis: str | None = None,
                 scale: str | None = None, N=None, samples=None) -> dict:
    """Record the numbers behind a claim for the validation report (module docstring).

    Parameters
    ----------
    claim_id : str
        "C1" ... "C22".
    measured : dict or number or str
        Measured values (name -> value); arrays become lists.
    tolerance : str or dict
        The tolerance applied and its origin.
    verdict : str, optional
        e.g. "reproduced", "not reproduced", "partly reproduced"; None lets pytest's outcome decide.
    figures : sequence of str
        Figure ids (``"fig_3_10"``) that show the claim.
    note : str
        One line of context (e.g. where the thesis disagrees).
    test : str, optional
        Test id; default the running pytest test (``PYTEST_CURRENT_TEST``).
    headline : str, optional
        The claim's one-line number as measured (e.g. "k* = 2.21 +- 0.05 (phi = 0.90)"), shown
        next to the thesis's statement.
    thesis : str, optional
        The thesis's own number for the same quantity, where it states one (e.g.
        "G_NA ~ 0 at k_T/k_N = 2.0 (Sec. 3.4.2)"); the report prints thesis and ours in one line.
    scale, N, samples : optional
        Scale ('quick'/'paper'), number of grains and number of samples behind the headline.

    Returns
    -------
    dict
        The line written (also when ``THESIS_REPRO_CLAIMS`` is unset and nothing is written).
    """
    if claim_id not in CLAIMS:
        raise ValueError(f"claim_id must be one of C1..C22, got {claim_id!r}")
    if verdict is not None and not isinstance(verdict, str):
        raise ValueError(f"verdict must be a str or None, got {verdict!r}")
    if isinstance(figures, str):
        figures = [figures]
    if test is None:
        test = settings.current_test()
    line = {"claim": claim_id, "measured": _jsonable(measured), "tolerance": _jsonable(tolerance),
            "verdict": verdict, "figures": [str(f) for f in figures], "note": str(note),
            "test": test, "headline": None if headline is None else str(headline),
            "thesis": None if thesis is None else str(thesis),
            "scale": None if scale is None else str(scale), "N": _jsonable(N),
            "samples": _jsonable(samples),
            "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    path = settings.claims_file()
    if path:
        data = (json.dumps(line, allow_nan=False) + "\n").encode()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            os.write(fd, data)   # one write with O_APPEND: lines from parallel tests don't mix
        finally:
            os.close(fd)
    return line


def read_claims(path) -> list[dict]:
    """Lines written by :func:`record_claim` (unparsable lines are skipped).

    Parameters
    ----------
    path : str or Path
        The JSON-lines file.

    Returns
    -------
    list of dict
        One per line; [] when the file is missing.
    """
    out = []
    p = Path(path)
    if not p.exists():
        return out
    for ln in p.read_text().splitlines():
        try:
            d = json.loads(ln)
        except ValueError:
            continue
        if isinstance(d, dict) and d.get("claim") in CLAIMS:
            out.append(d)
    return out


# --------------------------------------------------------------------------------------------
# pytest plugin (-p thesis_repro.app.report)
# --------------------------------------------------------------------------------------------
_OUTCOMES: dict = {}
_ITEMS: dict = {}


def _item_claims(item) -> list[str]:
    name = getattr(item, "originalname", None) or item.name
    ids = claim_ids(name)
    doc = getattr(getattr(item, "function", None), "__doc__", None) or ""
    if not ids and doc.strip():
        ids = claim_ids(doc.strip().splitlines()[0])
    if not ids:
        ids = claim_ids(Path(str(getattr(item, "fspath", ""))).stem)
    if not ids:
        ids = claim_ids(doc)[:1]
    return ids


def pytest_collection_modifyitems(session, config, items):
    """pytest hook of the validation run: keep the claims asked for and note each test's claims.

    With ``THESIS_REPRO_ONLY_CLAIMS`` set (:func:`thesis_repro.store.settings.only_claims`) the
    tests of no listed claim are deselected; every kept test's claims and the first line of its
    docstring are noted for the outcomes file.

    Parameters
    ----------
    session : pytest.Session
        The test session.
    config : pytest.Config
        The pytest configuration (its hook reports the deselected tests).
    items : list of pytest.Item
        The collected tests, changed in place.
    """
    only = settings.only_claims()
    keep, drop = [], []
    for item in items:
        ids = _item_claims(item)
        if only and not set(ids) & set(only):
            drop.append(item)
            continue
        keep.append(item)
        doc = getattr(getattr(item, "function", None), "__doc__", None) or ""
        _ITEMS[item.nodeid] = {"claims": ids,
                               "doc": doc.strip().splitlines()[0] if doc.strip() else ""}
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


def pytest_runtest_logreport(report):
    """pytest hook: accumulate each test's outcome, duration [s] and failure line.

    Parameters
    ----------
    report : pytest.TestReport
        One phase (setup, call, teardown) of one test.
    """
    rec = _OUTCOMES.setdefault(report.nodeid, {"nodeid": report.nodeid, "outcome": "passed",
                                               "duration": 0.0, "message": ""})
    rec["duration"] += float(getattr(report, "duration", 0.0) or 0.0)
    if report.when == "call" and hasattr(report, "wasxfail"):
        rec["outcome"] = "xfailed" if report.skipped else "xpassed"
    elif report.failed:
        rec["outcome"] = "failed" if report.when == "call" else "error"
        rec["message"] = _crash_line(report)
    elif report.skipped and rec["outcome"] == "passed":
        rec["outcome"] = "skipped"
        lr = report.longrepr
        rec["message"] = str(lr[2]) if isinstance(lr, tuple) and len(lr) == 3 else ""


def _crash_line(report) -> str:
    lr = report.longrepr
    crash = getattr(getattr(lr, "reprcrash", None), "message", None)
    text = crash if crash else str(lr)
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return (lines[0] if lines else "")[:600]


def pytest_sessionfinish(session, exitstatus):
    """pytest hook of the validation run: write the test outcomes file atomically.

    Does nothing unless ``THESIS_REPRO_OUTCOMES`` names the file
    (:func:`thesis_repro.store.settings.outcomes_file`); a test collected but never reported is
    written as "not run".

    Parameters
    ----------
    session : pytest.Session
        The test session.
    exitstatus : int
        pytest's exit status, written into the file.
    """
    path = settings.outcomes_file()
    if not path:
        return
    tests = []
    for nodeid, rec in _OUTCOMES.items():
        info = _ITEMS.get(nodeid, {})
        tests.append({**rec, "claims": info.get("claims", claim_ids(nodeid)),
                      "doc": info.get("doc", "")})
    for nodeid, info in _ITEMS.items():   # collected but never reported (e.g. interrupted)
        if nodeid not in _OUTCOMES:
            tests.append({"nodeid": nodeid, "outcome": "not run", "duration": 0.0, "message": "",
                          **info})
    out = {"exitstatus": int(exitstatus), "tests": tests,
           "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    atomic.write_text(path, json.dumps(out, indent=1))


# --------------------------------------------------------------------------------------------
# summary and report
# --------------------------------------------------------------------------------------------
def build_summary(outcomes: dict | None, claims: list[dict], figures_dir=None, *,
                  scale: str | None = None) -> dict:
    """Per-claim verdicts from the pytest outcomes and the recorded claim lines.

    Parameters
    ----------
    outcomes : dict, optional
        Test outcomes as written by :func:`pytest_sessionfinish`; None when the tests were not
        run.
    claims : list of dict
        Recorded claim lines (:func:`read_claims`).
    figures_dir : str or Path, optional
        Folder whose figure files are linked per claim.
    scale : {"quick", "paper"}, optional
        Scale of the run, recorded.

    Returns
    -------
    dict
        ``{"claims": {cid: {...}}, "tests": [...], "scale": ..., "time": ...}`` where each claim
        has ``section, statement, verdict, test_verdict, tests (nodeid, outcome, message),
        records (recorded lines), figures (ids present in figures_dir)``.
    """
    tests = list((outcomes or {}).get("tests", []))
    fdir = Path(figures_dir) if figures_dir is not None else None
    out = {}
    for cid, (section, statement, default_figs) in CLAIMS.items():
        ts = [t for t in tests if cid in t.get("claims", [])]
        recs = [c for c in claims if c.get("claim") == cid]
        outcomes_ = [t["outcome"] for t in ts]
        if any(o in ("failed", "error") for o in outcomes_):
            test_verdict = "FAIL"
        elif any(o in ("passed", "xpassed") for o in outcomes_):
            test_verdict = "PASS"
        elif ts:
            test_verdict = "not run"
        else:
            test_verdict = None
        recorded = []
        for r in recs:
            v = r.get("verdict")
            if v and v not in recorded:
                recorded.append(v)
        if test_verdict == "FAIL":
            verdict = "FAIL" + (f" ({'; '.join(recorded)})" if recorded else "")
        elif recorded:
            verdict = "; ".join(recorded)
        elif test_verdict:
            verdict = test_verdict
        elif recs:
            verdict = "recorded (no test outcome)"
        else:
            verdict = "not yet computed"
        figs = list(default_figs)
        for r in recs:
            figs += [f for f in r.get("figures", []) if f not in figs]
        if fdir is not None:
            figs = [f for f in figs if (fdir / f"{f}.png").exists()]
        out[cid] = {"section": section, "statement": statement, "verdict": verdict,
                    "test_verdict": test_verdict,
                    "tests": [{"nodeid": t["nodeid"], "outcome": t["outcome"],
                               "message": t.get("message", ""),
                               "duration": t.get("duration", 0.0)} for t in ts],
                    "records": recs, "figures": figs}
    return {"claims": out, "tests": tests, "scale": scale,
            "exitstatus": (outcomes or {}).get("exitstatus"),
            "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def is_partial(summary: dict | None) -> bool:
    """True for the summary of a validation run restricted by ``--only`` or ``-k``.

    Parameters
    ----------
    summary : dict or None
        Validation summary.

    Returns
    -------
    bool
    """
    return bool(summary) and bool(summary.get("partial") or summary.get("only_claims")
                                  or summary.get("keyword"))


def load_summary(results_dir=None, *, partial: bool = False) -> dict | None:
    """The last full validation summary (``<results>/_validation/summary.json``) or None.

    A summary of a partial run (``--only`` / ``-k``, :func:`is_partial`) never stands for the
    full verdicts: it is returned only with ``partial=True`` (then from ``partial.json``, where
    ``thesis-repro validate`` keeps it).

    Parameters
    ----------
    results_dir : str or Path, optional
        The results folder (default ``THESIS_REPRO_RESULTS`` or ``./results``).
    partial : bool
        Accept the summary of a partial run.

    Returns
    -------
    dict or None
    """
    root = Path(results_dir) if results_dir is not None else settings.results_root()
    p = root / "_validation" / ("partial.json" if partial else "summary.json")
    if not p.exists():
        return None
    try:
        s = json.loads(p.read_text())
    except ValueError:
        return None
    if not isinstance(s, dict) or (not partial and is_partial(s)):
        return None
    return s


def describe_claim(summary: dict | None, claim_id: str) -> str:
    """Text of one claim's verdict and numbers from a validation summary (Chapter 5).

    Everything in it comes from ``summary`` (:func:`build_summary`); a missing summary or a
    claim without tests gives "not yet computed".

    Parameters
    ----------
    summary : dict or None
        Validation summary (:func:`build_summary`).
    claim_id : str
        ``"C1"`` ... ``"C22"``.

    Returns
    -------
    str
    """
    if claim_id not in CLAIMS:
        raise ValueError(f"claim_id must be one of C1..C22, got {claim_id!r}")
    section, statement, _ = CLAIMS[claim_id]
    head = f"{claim_id} ({section}): {statement}"
    if summary is None or claim_id not in summary.get("claims", {}):
        return f"{head}\n  verdict: not yet computed (no validation summary; run `thesis-repro " \
               f"validate` or `thesis-repro reproduce`)"
    e = summary["claims"][claim_id]
    lines = [head, f"  verdict: {e['verdict']}"
             + (f"  [validation at scale {summary.get('scale')}, {summary.get('time', '')}]"
                if e["verdict"] != "not yet computed" else "")]
    for r in e.get("records", []):
        if r.get("headline"):
            _, _, sc = claim_headline({"records": [r]})
            lines.append(f"  ours: {r['headline']}" + (f" ({sc})" if sc else "")
                         + (f"; thesis: {r['thesis']}" if r.get("thesis") else ""))
        lines.append(f"  measured: {fmt_value(r.get('measured'))}")
        if r.get("tolerance") not in (None, ""):
            lines.append(f"  tolerance: {fmt_value(r.get('tolerance'))}")
        if r.get("note"):
            lines.append(f"  note: {r['note']}")
    for t in e.get("tests", []):
        lines.append(f"  test {t['nodeid']}: {t['outcome']}"
                     + (f" -- {t['message']}" if t.get("message") else ""))
    if e.get("figures"):
        lines.append("  figures: " + ", ".join(e["figures"]))
    return "\n".join(lines)


def print_claims(*claim_ids: str, results_dir=None) -> None:
    """Print the stored verdict and numbers of each claim from the last validation summary.

    Each claim as :func:`describe_claim` words it, from the last full validation summary
    (:func:`load_summary`): a chapter's measured verdicts, never typed by hand.

    Parameters
    ----------
    *claim_ids : str
        The claims, e.g. ``"C14"``.
    results_dir : path-like, optional
        Folder of the validation summary (default: that of :func:`load_summary`).
    """
    summary = load_summary(results_dir)
    for c in claim_ids:
        print(describe_claim(summary, c))
        print()


def verdict_counts(summary: dict | None) -> dict:
    """Number of claims per verdict over the claims of a validation summary.

    Parameters
    ----------
    summary : dict or None
        A validation summary (:func:`load_summary`); None counts nothing.

    Returns
    -------
    dict
        ``{verdict: number of claims}``, sorted by verdict (empty if None).
    """
    counts = {}
    for e in (summary or {}).get("claims", {}).values():
        counts[e["verdict"]] = counts.get(e["verdict"], 0) + 1
    return dict(sorted(counts.items()))


def fmt_value(v) -> str:
    """Compact text of a measured value (4 significant digits).

    Parameters
    ----------
    v : object
        Number, string, list or dict (nested values formatted alike).

    Returns
    -------
    str
    """
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        if len(v) > 8:
            return "[" + ", ".join(fmt_value(x) for x in v[:8]) + f", ... ({len(v)} values)]"
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "; ".join(f"{k} = {fmt_value(x)}" for k, x in v.items())
    return str(v)


def claim_text(entry: dict) -> tuple[str, str]:
    """(measured, tolerance) text of a claim's recorded lines.

    Parameters
    ----------
    entry : dict
        One claim of the summary (``summary["claims"][cid]``).

    Returns
    -------
    measured, tolerance : str
    """
    meas, tol = [], []
    for r in entry.get("records", []):
        m = fmt_value(r.get("measured"))
        if r.get("note"):
            m += f" ({r['note']})"
        if m and m not in meas:
            meas.append(m)
        t = fmt_value(r.get("tolerance"))
        if t and t not in tol:
            tol.append(t)
    return " | ".join(meas), " | ".join(tol)


def _first(joined: str) -> str:
    """First item of a " | "-joined headline text, and how many more there are."""
    if not joined:
        return "-"
    items = joined.split(" | ")
    return items[0] + (f" (+{len(items) - 1} more in details)" if len(items) > 1 else "")


def claim_headline(entry: dict) -> tuple[str, str, str]:
    """(ours, thesis, scale) text of a claim's recorded lines: the headline numbers, the thesis's
    own numbers and "scale, N = ..., n samples" (unique, joined by " | ").

    Parameters
    ----------
    entry : dict
        One claim of the summary (``summary["claims"][cid]``).

    Returns
    -------
    ours, thesis, scale : str
    """
    ours, th, sc = [], [], []
    for r in entry.get("records", []):
        if r.get("headline") and r["headline"] not in ours:
            ours.append(r["headline"])
        if r.get("thesis") and r["thesis"] not in th:
            th.append(r["thesis"])
        if r.get("scale") or r.get("N") is not None:
            t = ", ".join(x for x in (r.get("scale") or "",
                                      f"N = {r['N']}" if r.get("N") is not None else "",
                                      (f"{r['samples']} sample"
                                       + ("" if r["samples"] == 1 else "s"))
                                      if r.get("samples") is not None else "") if x)
            if t not in sc:
                sc.append(t)
    return " | ".join(ours), " | ".join(th), " | ".join(sc)


def beside_thesis(summary: dict) -> list[str]:
    """One line per recorded thesis number: "C9: thesis <value> — ours <headline> (<scale>)".

    Parameters
    ----------
    summary : dict
        Validation summary (:func:`build_summary`).

    Returns
    -------
    list of str
    """
    out = []
    for cid, e in summary.get("claims", {}).items():
        for r in e.get("records", []):
            if r.get("thesis"):
                _, _, sc = claim_headline({"records": [r]})
                ln = f"{cid}: thesis {r['thesis']} — ours {r.get('headline') or '-'}" + (
                    f" ({sc})" if sc else "")
                if ln not in out:
                    out.append(ln)
    return out


def _md_cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def write_report(summary: dict, out_dir, figures_dir, *, chapters: list | None = None,
                 timings: dict | None = None) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` into ``out_dir`` (atomic).

    Parameters
    ----------
    summary : dict
        From :func:`build_summary`.
    out_dir, figures_dir : path
        Report folder and figure folder (links are relative from the report to the figures).
    chapters : list of dict, optional
        Chapter runs (``ChapterRun.as_dict()``) to list with status, time and notebook link.
    timings : dict, optional
        Named durations [s] (e.g. chapters, validation, total) for the closing note.

    Returns
    -------
    md, html : Path
        The two files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fdir = Path(figures_dir)

    def rel(p):
        return os.path.relpath(Path(p).resolve(), out_dir.resolve())

    claims = summary.get("claims", {})
    md = ["# Validation report", "",
          f"Scale: **{summary.get('scale') or 'unknown'}** · generated {summary.get('time', '')} "
          f"by `thesis-repro` · claims of SPEC §5 (C1-C22).", ""]
    counts = {}
    for e in claims.values():
        k = e["verdict"].split(" ")[0] if e["verdict"].startswith(("FAIL", "PASS")) else e["verdict"]
        counts[k] = counts.get(k, 0) + 1
    md += ["Verdicts: " + ", ".join(f"{v}: {n}" for v, n in sorted(counts.items())), ""]
    md += ["| Claim | Where | Statement | Verdict | Ours (headline) | Thesis's number | "
           "Scale, N, samples | Measured | Tolerance | Tests | Figures |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for cid, e in claims.items():
        meas, tol = claim_text(e)
        ours, th, sc = claim_headline(e)
        tests = ", ".join(f"{t['nodeid'].split('::')[-1]}: {t['outcome']}" for t in e["tests"])
        figs = " ".join(f"[{f}]({rel(fdir / (f + '.png'))})" for f in e["figures"])
        md.append("| " + " | ".join(_md_cell(x) for x in (cid, e["section"], e["statement"],
                                                             e["verdict"], ours or "-", th or "-",
                                                             sc or "-", meas or "-", tol or "-",
                                                             tests or "-", figs or "-")) + " |")
    side = beside_thesis(summary)
    if side:
        md += ["", "## Beside the thesis", ""] + [f"- {_md_cell(x)}" for x in side]
    fails = [(cid, t) for cid, e in claims.items() for t in e["tests"]
             if t["outcome"] in ("failed", "error")]
    if fails:
        md += ["", "## Failure messages", ""]
        md += [f"- **{cid}** `{t['nodeid']}`: {t['message']}" for cid, t in fails]
    other = [t for t in summary.get("tests", []) if not t.get("claims")]
    if other:
        md += ["", "## Validation tests without a claim id", ""]
        md += [f"- `{t['nodeid']}`: {t['outcome']}" for t in other]
    if chapters:
        md += ["", "## Chapters", "", "| Chapter | Status | Time [s] | Notebook | Error |",
               "|---|---|---|---|---|"]
        for c in chapters:
            nb = f"[{Path(c['notebook']).name}]({rel(c['notebook'])})" if c.get("notebook") else "-"
            status = ("ok (unchanged, not re-executed)" if c.get("cached") else "ok") if c["ok"] \
                else "FAILED"
            md.append(f"| {c['name']} | {status} | {c['seconds']:.1f} | {nb} | "
                      f"{_md_cell(c.get('error', '')) or '-'} |")
    present = sorted((p.stem for p in fdir.glob("fig_*.png")) if fdir.is_dir() else [],
                     key=lambda f: (FIGURES.index(f), "") if f in FIGURES else (len(FIGURES), f))
    missing = [f for f in FIGURES if f not in present]
    md += ["", "## Figures", "",
           f"Produced ({len(present)}): " + (", ".join(f"[{f}]({rel(fdir / (f + '.png'))})"
                                                         for f in present) or "none"), "",
           f"Missing from SPEC §4 ({len(missing)}): " + (", ".join(missing) or "none")]
    if timings:
        md += ["", "## Times", ""] + [f"- {k}: {v:.1f} s" for k, v in timings.items()]
    md_text = "\n".join(md) + "\n"

    h = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>thesis_repro validation report"
         "</title><style>body{font-family:sans-serif;margin:2em;max-width:1400px}"
         "table{border-collapse:collapse;width:100%;table-layout:fixed}"
         "td,th{border:1px solid #ccc;padding:4px;vertical-align:top;font-size:90%;"
         "overflow-wrap:anywhere}.PASS{background:#dfd}.FAIL{background:#fdd}"
         ".other{background:#ffd}img{max-width:100%}summary{cursor:pointer;color:#225}"
         "</style></head><body>", "<h1>Validation report</h1>",
         f"<p>Scale: <b>{html.escape(str(summary.get('scale') or 'unknown'))}</b> · generated "
         f"{html.escape(summary.get('time', ''))} · claims of SPEC §5 (C1-C22).</p>",
         "<p>" + html.escape(md[4]) + "</p>",
         "<table><colgroup><col style='width:4%'><col style='width:7%'><col style='width:20%'>"
         "<col style='width:9%'><col style='width:20%'><col style='width:13%'><col style='width:9%'>"
         "<col style='width:10%'><col style='width:8%'></colgroup>"
         "<tr><th>Claim</th><th>Where</th><th>Statement</th><th>Verdict</th>"
         "<th>Ours (headline)</th><th>Thesis's number</th><th>Scale, N, samples</th>"
         "<th>Measured, tolerance, tests</th><th>Figures</th></tr>"]
    for cid, e in claims.items():
        meas, tol = claim_text(e)
        ours, th, sc = claim_headline(e)
        cls = "PASS" if e["verdict"].startswith("PASS") or e["verdict"].startswith("reproduced") \
            else "FAIL" if e["verdict"].startswith(("FAIL", "not reproduced")) else "other"
        tests = "<br>".join(html.escape(f"{t['nodeid'].split('::')[-1]}: {t['outcome']}")
                            + (f"<br><small>{html.escape(t['message'])}</small>" if t["message"] else "")
                            for t in e["tests"])
        figs = " ".join(f"<a href='{html.escape(rel(fdir / (f + '.png')))}'><img alt='{f}' "
                        f"src='{html.escape(rel(fdir / (f + '.png')))}'></a>" for f in e["figures"])
        h.append(f"<tr class='{cls}'><td>{cid}</td><td>{html.escape(e['section'])}</td>"
                 f"<td>{html.escape(e['statement'])}</td><td>{html.escape(e['verdict'])}</td>"
                 f"<td>{html.escape(_first(ours))}</td><td>{html.escape(_first(th))}</td>"
                 f"<td>{html.escape(_first(sc))}</td>"
                 # every headline and the long measurement logs stay behind a disclosure, so
                 # each row shows one line of each and stays short
                 f"<td><details><summary>details</summary>"
                 f"<p><b>Ours:</b> {html.escape(ours or '-')}</p>"
                 f"<p><b>Thesis:</b> {html.escape(th or '-')}</p>"
                 f"<p><b>Scale:</b> {html.escape(sc or '-')}</p><p><b>Measured:</b> "
                 f"{html.escape(meas or '-')}</p><p><b>Tolerance:</b> {html.escape(tol or '-')}</p>"
                 f"<p><b>Tests:</b><br>{tests or '-'}</p></details></td><td>{figs or '-'}</td></tr>")
    h.append("</table>")
    if side:
        h.append("<h2>Beside the thesis</h2><ul>" + "".join(f"<li>{html.escape(x)}</li>"
                                                          for x in side) + "</ul>")
    if chapters:
        h.append("<h2>Chapters</h2><table><tr><th>Chapter</th><th>Status</th><th>Time [s]</th>"
                 "<th>Notebook</th><th>Error</th></tr>")
        for c in chapters:
            nb = (f"<a href='{html.escape(rel(c['notebook']))}'>{html.escape(Path(c['notebook']).name)}"
                  "</a>") if c.get("notebook") else "-"
            h.append(f"<tr class='{'PASS' if c['ok'] else 'FAIL'}'><td>{html.escape(c['name'])}</td>"
                     f"<td>{'ok' if c['ok'] else 'FAILED'}</td><td>{c['seconds']:.1f}</td>"
                     f"<td>{nb}</td><td>{html.escape(c.get('error', ''))}</td></tr>")
        h.append("</table>")
    h.append(f"<h2>Figures</h2><p>Produced ({len(present)}):</p><p>")
    h += [f"<a href='{html.escape(rel(fdir / (f + '.png')))}'>{f}</a> "
          f"(<a href='{html.escape(rel(fdir / (f + '.pdf')))}'>pdf</a>, "
          f"<a href='{html.escape(rel(fdir / (f + '.csv')))}'>csv</a>)<br>" for f in present]
    h.append(f"</p><p>Missing from SPEC §4 ({len(missing)}): {html.escape(', '.join(missing) or 'none')}</p>")
    if timings:
        h.append("<h2>Times</h2><ul>" + "".join(f"<li>{html.escape(k)}: {v:.1f} s</li>"
                                                for k, v in timings.items()) + "</ul>")
    h.append("</body></html>")
    paths = []
    for name, text in (("report.md", md_text), ("report.html", "\n".join(h) + "\n")):
        paths.append(atomic.write_text(out_dir / name, text))
    return paths[0], paths[1]


__all__ = ["CLAIMS", "FIGURES", "record_claim", "read_claims", "claim_ids", "build_summary",
           "load_summary", "write_report", "describe_claim", "fmt_value", "claim_text",
           "claim_headline", "beside_thesis"]
