"""The ``thesis-repro`` command: reproduce the thesis at any scale.

Verbs
-----
``reproduce``  run every chapter as a notebook (computations cached in the result store), the
               validation suite, Chapter 5, and write ``report.md`` / ``report.html``.
``figures``    regenerate all figures from stored results only (no recomputation).
``validate``   run the validation suite and print the claims' verdicts as a table.
``bench``      run the benchmark suite and print a summary.
``notebook``   execute one chapter into an ``.ipynb`` with outputs.
``report``     rewrite report.md / report.html from the last validation summary.
``results``    list (and verify) the records of the result store.
``analyze``    analyse a packing from a LAMMPS data/dump or GSD file into a report folder.

Exit codes: 0 success, 1 something failed (listed in the output and the report), 2 bad input
(one line on stderr, no traceback), 130 interrupted.  Each verb has a handler
``cmd_<verb>(args) -> int`` that takes the parsed ``argparse.Namespace`` and returns that code.
"""
from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from thesis_repro.kernel import atomic
from thesis_repro.store import settings

PACKAGE_DIR = Path(__file__).resolve().parents[1]   # thesis_repro/
SCALES = ("quick", "paper")

EPILOG_MAIN = """\
examples:
  thesis-repro reproduce                         # everything at the quick scale (minutes)
  thesis-repro reproduce --only ch3,appD         # two chapters, then validation and report
  thesis-repro reproduce --scale paper --scheduler tcp://10.0.0.5:8786
  thesis-repro figures                           # figures again from stored results
  thesis-repro validate --only C7,C9             # verdicts of two claims
  thesis-repro notebook ch3                      # figures/ch3_....ipynb with outputs
  thesis-repro results --verify                  # what is stored, checksums checked
  thesis-repro analyze packing.data --relax      # a LAMMPS/GSD packing: jamming, DOS, G
"""


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {v}")
    return v


def _csv(text):
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list, got an empty one")
    return items


# --------------------------------------------------------------------------------------------
# parser
# --------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``thesis-repro`` with one sub-parser per verb.

    Returns
    -------
    argparse.ArgumentParser
    """
    fmt = argparse.RawDescriptionHelpFormatter
    p = _Parser(prog="thesis-repro", formatter_class=fmt, epilog=EPILOG_MAIN,
                description="Reproduce 'Eigenvalue analysis of amorphous solids consisting of "
                            "frictional grains under athermal quasistatic shear': figures, "
                            "notebooks and a validation report of claims C1-C22.")
    from thesis_repro import __version__
    p.add_argument("--version", action="version", version=f"thesis-repro {__version__}")
    sub = p.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)

    def common(sp, *, scale=True, results=True, figures=True, chapters=False, validation=False):
        if scale:
            sp.add_argument("--scale", choices=SCALES,
                            default=settings.get("THESIS_REPRO_SCALE", "quick"),
                            help="quick (small N, minutes; default) or paper (thesis sizes)")
        if results:
            sp.add_argument("--results", metavar="DIR",
                            default=settings.get("THESIS_REPRO_RESULTS", "results"),
                            help="result store folder (default ./results)")
        if figures:
            sp.add_argument("--figures", metavar="DIR",
                            default=settings.get("THESIS_REPRO_FIGURES", "figures"),
                            help="figure, notebook and report folder (default ./figures)")
        if chapters:
            sp.add_argument("--chapters", metavar="DIR", default=None,
                            help="folder of chapter scripts (default ./chapters or the checkout's)")
            sp.add_argument("--timeout", type=_positive_float, default=3600.0, metavar="S",
                            help="time limit per chapter notebook in seconds (default 3600)")
        if validation:
            sp.add_argument("--validation", metavar="DIR", default=None,
                            help="folder of the validation suite (default ./validation or the "
                                 "checkout's)")

    r = sub.add_parser("reproduce", formatter_class=fmt, help="run everything: chapters, "
                       "figures, validation, report",
                       description="Run every chapter as a notebook (results cached in the store, "
                                   "so an interrupted run resumes; a chapter unchanged since its "
                                   "last successful run, with its notebook and figures present, "
                                   "is not executed again), the validation suite (verdicts "
                                   "reused while the sources are unchanged), then Chapter 5, and "
                                   "write report.md, report.html and the HTML book (index.html "
                                   "with the claims table, one page per chapter) beside the "
                                   "figures.\n\n"
                                   "Measured time of the quick scale on a 2-core machine, empty "
                                   "store:\n"
                                   "  428 s wall (7.1 min) at load 1-3 (the README's fresh-clone "
                                   "run);\n"
                                   "  735 s wall, 287 CPU-s at load 4-8 (other jobs running);\n"
                                   "  about 20 s for a second run with nothing changed (README).",
                       epilog="examples:\n  thesis-repro reproduce\n"
                              "  thesis-repro reproduce --only ch2,ch3 --workers 2\n"
                              "  thesis-repro reproduce --scale paper --scheduler tcp://host:8786\n"
                              "  thesis-repro reproduce --results /data/results --figures out/\n")
    common(r, chapters=True, validation=True)
    r.add_argument("--only", type=_csv, metavar="LIST",
                   help="comma-separated chapters (prefixes like ch3, appD, or file stems)")
    r.add_argument("--workers", type=_positive_int, metavar="N",
                   help="worker processes for the chapters' sweeps (default: all cores)")
    r.add_argument("--scheduler", metavar="ADDRESS",
                   help="dask.distributed scheduler (tcp://host:port, a scheduler JSON file, or "
                        "'local'); needs the [dask] extra")
    r.add_argument("--report", metavar="DIR", help="report folder (default: the figure folder)")
    r.add_argument("--no-validate", action="store_true", help="skip the validation suite")
    r.add_argument("--revalidate", action="store_true",
                   help="rerun the validation suite even if the sources are unchanged since its "
                        "last run at this scale")
    r.add_argument("--rerun", action="store_true",
                   help="execute every chapter even if it, the package and the scale are "
                        "unchanged since its last successful run")

    f = sub.add_parser("figures", formatter_class=fmt,
                       help="regenerate figures from stored results (no recomputation)",
                       description="Execute the chapters with THESIS_REPRO_NO_COMPUTE=1: every "
                                   "computation of a chapter is a record of the result store "
                                   "(packings, spectra, AQS runs, measurements), loaded here; a "
                                   "missing record fails the chapter with NotComputedError naming "
                                   "it (run `thesis-repro reproduce`).  Only plotting and small "
                                   "analyses of the loaded results run.  Writes the HTML book "
                                   "(index.html, one page per chapter) beside the figures.",
                       epilog="examples:\n  thesis-repro figures\n  thesis-repro figures --only ch4\n")
    common(f, chapters=True)
    f.add_argument("--only", type=_csv, metavar="LIST", help="comma-separated chapters")

    v = sub.add_parser("validate", formatter_class=fmt, help="run the validation suite, "
                       "print verdicts per claim",
                       description="Run pytest on the validation suite with the claims plugin; "
                                   "print claim, verdict, measured numbers and tolerance; write "
                                   "<results>/_validation/summary.json and the report.",
                       epilog="examples:\n  thesis-repro validate\n"
                              "  thesis-repro validate --only C7,C9\n"
                              "  thesis-repro validate -k verlet\n")
    common(v, validation=True)
    v.add_argument("--only", type=_csv, metavar="CLAIMS", help="comma-separated claim ids (C1..C22)")
    v.add_argument("-k", metavar="EXPR", dest="keyword", help="pytest -k expression")
    v.add_argument("--report", metavar="DIR", help="report folder (default: the figure folder)")

    b = sub.add_parser("bench", formatter_class=fmt, help="run the benchmarks, print a summary",
                       description="Run pytest-benchmark on the benchmark suite "
                                   "(--benchmark-only, OPENBLAS_NUM_THREADS=1 unless set) and "
                                   "summarise: median time and peak memory per benchmark, the "
                                   "stage x N table with fitted cost exponents (t ~ N^a), and "
                                   "alternatives side by side as time ratios with the accuracy "
                                   "each reached. Raw data: <results>/_bench/benchmark.json.",
                       epilog="examples:\n  thesis-repro bench\n  thesis-repro bench -k force\n"
                              "  thesis-repro bench -k stages --cpu-time --markdown bench.md\n"
                              "  thesis-repro bench --json results/_bench/benchmark.json "
                              "--markdown bench.md\n")
    common(b, scale=False, figures=False)
    b.add_argument("--benchmarks", metavar="DIR", default=None,
                   help="benchmark folder (default tests/benchmarks)")
    b.add_argument("-k", metavar="EXPR", dest="keyword", help="pytest -k expression")
    b.add_argument("--markdown", metavar="FILE", default=None,
                   help="also write the summary as Markdown (tables for the README)")
    b.add_argument("--json", metavar="FILE", dest="from_json", default=None,
                   help="summarise this pytest-benchmark JSON instead of running the suite")
    b.add_argument("--cpu-time", action="store_true",
                   help="time with time.process_time (CPU time of the process) instead of the "
                        "wall clock: on a shared, loaded machine the wall time of a long call "
                        "includes the time other processes held the core")

    n = sub.add_parser("notebook", formatter_class=fmt, help="execute one chapter into an .ipynb",
                       description="Execute one chapter (prefix, stem or path) as a notebook "
                                   "with outputs.",
                       epilog="examples:\n  thesis-repro notebook ch3\n"
                              "  thesis-repro notebook appD --out /tmp/appD.ipynb\n"
                              "  thesis-repro notebook chapters/ch2_verlet_accuracy.py\n")
    n.add_argument("chapter", metavar="CHAPTER", help="chapter prefix (ch3, appD), stem or path")
    common(n, chapters=True)
    n.add_argument("--out", metavar="PATH", help="notebook path (default <figures>/<chapter>.ipynb)")

    rp = sub.add_parser("report", formatter_class=fmt, help="rewrite the report from stored verdicts",
                        description="Rewrite report.md and report.html from "
                                    "<results>/_validation/summary.json (no computation).",
                        epilog="examples:\n  thesis-repro report\n  thesis-repro report --report out/\n")
    common(rp, scale=False)
    rp.add_argument("--report", metavar="DIR", help="report folder (default: the figure folder)")

    rs = sub.add_parser("results", formatter_class=fmt, help="list the result store",
                        description="List the units in the store: records per name, total and "
                                    "mean compute time per unit; --verify checks every checksum.",
                        epilog="examples:\n  thesis-repro results\n  thesis-repro results --verify\n"
                               "  thesis-repro results --repack\n")
    common(rs, scale=False, figures=False)
    rs.add_argument("--verify", action="store_true", help="verify every record's checksum/schema")
    rs.add_argument("--clean", action="store_true", help="remove temporary files of killed writers")
    rs.add_argument("--repack", action="store_true",
                    help="rewrite uncompressed records deflated (arrays checked equal)")
    _add_analyze_parser(sub, fmt)
    return p


def _add_analyze_parser(sub, fmt):
    a = sub.add_parser("analyze", formatter_class=fmt, help="analyse a packing from a LAMMPS "
                       "data/dump or GSD file",
                       description="Analyse any 2D disk packing: force balance, jamming "
                                   "(rattlers, isostatic count), phi, pressure, Z, the frictional "
                                   "Jacobian's DOS with psi^T/psi^R and p_n, G = G_A + G_NA by the "
                                   "direct solve (optionally simulated), lambda_min. Writes "
                                   "summary.json, CSV tables and PNG figures into --out.",
                       epilog="examples:\n  thesis-repro analyze packing.data\n"
                              "  thesis-repro analyze traj.gsd --frame -1 --model harmonic "
                              "--kt 0.5\n"
                              "  thesis-repro analyze lammps.data --relax --simulate --out rep/\n")
    a.add_argument("file", metavar="FILE", help="LAMMPS data file (atom_style sphere), LAMMPS "
                   "custom dump or GSD file")
    a.add_argument("--format", choices=("lammps-data", "lammps-dump", "gsd"), default=None,
                   help="file format (default: from the suffix or the content)")
    a.add_argument("--frame", type=int, default=-1, help="frame of a dump or GSD file (default "
                   "-1, the last)")
    a.add_argument("--model", choices=("hertz", "harmonic"), default="hertz",
                   help="contact model of the Jacobian (default hertz, Chapter 3)")
    a.add_argument("--kt", type=float, default=1.0, metavar="KT",
                   help="k_T / k_N >= 0 (default 1; 0 is frictionless)")
    a.add_argument("--relax", action="store_true", help="relax to |F| < F_Th with the model first")
    a.add_argument("--tol", type=_positive_float, default=None, metavar="F",
                   help="F_Th in units of k_N d^(3/2) (hertz) or k_N d (harmonic); default 1e-14")
    a.add_argument("--simulate", action="store_true",
                   help="also measure G by a step strain and relaxation (Eq. 3.18)")
    a.add_argument("--dgamma", type=_positive_float, default=1e-6,
                   help="strain step of --simulate (default 1e-6)")
    a.add_argument("--out", metavar="DIR", default=None,
                   help="report folder (default ./<FILE stem>_analysis)")


def cmd_analyze(args) -> int:
    """``thesis-repro analyze FILE``: one line per headline number; exit 2 when the packing
    cannot be analysed (the reason in one line).
    """
    from thesis_repro.app.analyze import AnalysisError, analyze
    out = Path(args.out) if args.out else Path(f"{Path(args.file).stem}_analysis")
    try:
        res = analyze(args.file, args.model, kt=args.kt, relax=args.relax, tol=args.tol,
                      simulate=args.simulate, dgamma=args.dgamma, out=out,
                      format=args.format, frame=args.frame)
    except (AnalysisError, ValueError) as exc:
        print(f"thesis-repro: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    n = res.numbers
    jm, rg, lm = n["jamming"], n["rigidity"], n["lambda_min"]
    _say(f"{args.file}: N = {n['N']}, phi = {n['phi']:.6f}, gamma = {n['gamma']:.6g}")
    _say(f"force balance: max |F| = {n['force_balance']['residual']:.3e}"
         + (" (relaxed)" if n["force_balance"]["relaxed"] else ""))
    _say(f"jammed: Z = {jm['Z']:.4f} (touching {jm['Z_touching']:.4f}), backbone Z = "
         f"{jm['Z_backbone']:.4f} vs Z_iso = {jm['Z_iso']:.4f}, {jm['n_rattlers']} rattlers")
    _say(f"pressure P = {n['pressure']:.6g}, sigma_xy = {n['sigma_xy']:.6g}")
    _say(f"G = {rg['G']:.6g} (G_A = {rg['G_A']:.6g}, G_NA = {rg['G_NA']:.6g}; eigen-expansion "
         f"G = {rg['G_eigen']:.6g})")
    if "simulation" in n:
        sim = n["simulation"]
        _say(f"simulated G = {sim['G']:.6g}" if "G" in sim else f"simulation: {sim['error']}")
    _say(f"lambda_min(M^-1 J) = {lm['lambda_min_MJ']:.6g}"
         + (f", lambda_min(H) = {lm['lambda_min_hessian']:.6g}"
            if lm.get("lambda_min_hessian") is not None else ""))
    for w in n["spectrum_no_rattlers"]["warnings"]:
        _say(f"warning: {w}")
    _say(f"report: {out}/ ({', '.join(sorted(res.files))})")
    return 0


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def _dir(path, what, *, must_exist=False) -> Path:
    p = Path(path).expanduser()
    if must_exist and not p.is_dir():
        raise UsageError(f"{what} folder {str(p)!r} does not exist")
    if p.exists() and not p.is_dir():
        raise UsageError(f"{what} {str(p)!r} is not a folder")
    return p.resolve()


def _writable(path, what) -> Path:
    """Prove that the folder ``path`` exists and is writable, or can be created: a probe file is
    written (and removed) in it or in its nearest existing ancestor, so that a bad or read-only
    path fails in one line before any long work starts; nothing is created."""
    import tempfile
    p = Path(path).expanduser().absolute()
    base = p
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise UsageError(f"{what} folder {str(p)!r} cannot be created: {str(base)!r} is not a "
                         "folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".tmp-probe-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UsageError(f"{what} folder {str(p)!r} is not writable ({str(base)!r}: "
                         f"{exc.strerror or type(exc).__name__})") from None
    return p


def _check_paths(args):
    """Scale from the environment and the folders each verb writes, checked up front."""
    scale = getattr(args, "scale", None)
    if scale is not None and scale not in SCALES:      # argparse does not check a default
        raise UsageError(f"unknown scale {scale!r} (from THESIS_REPRO_SCALE); expected one of "
                         f"{', '.join(SCALES)}")
    verb = args.verb
    if verb in ("reproduce", "figures", "notebook") and not getattr(args, "workers", None):
        from thesis_repro.store.sweep import default_workers
        try:                            # the chapters' sweeps read it; fail here, not in each
            default_workers()
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if verb in ("reproduce", "validate", "bench"):
        _writable(args.results, "results")
    if verb in ("reproduce", "figures", "validate", "report"):
        _writable(args.report if getattr(args, "report", None) else args.figures,
                  "report" if getattr(args, "report", None) else "figures")
    if verb == "reproduce" and args.report:
        _writable(args.figures, "figures")
    if verb == "bench" and args.markdown:
        _writable(Path(args.markdown).expanduser().resolve().parent, "--markdown")
    if verb == "notebook":
        if args.out:
            out = Path(args.out).expanduser()
            if out.is_dir():
                raise UsageError(f"--out {str(out)!r} is a folder; give the notebook's file name")
            _writable(out.resolve().parent, "--out")
        else:
            _writable(args.figures, "figures")


def _failure_text(run, timeout) -> str:
    """One line for a failed chapter; a time-out names the chapter and the limit."""
    err = (run.error or "").strip()
    timed_out = ("timed out" in err.lower() or "time limit" in err.lower()
                 or (err and not err.strip("-")) or run.seconds >= timeout)
    if timed_out:
        return (f"{run.name} exceeded the time limit of {timeout:g} s (--timeout) after "
                f"{run.seconds:.1f} s")
    return err


def _chapters_dir(args) -> Path:
    from thesis_repro.app.runner import default_dir
    return _dir(args.chapters if args.chapters else default_dir("chapters"), "chapters",
                must_exist=True)


def _validation_dir(args) -> Path:
    from thesis_repro.app.runner import default_dir
    return _dir(args.validation if args.validation else default_dir("validation"), "validation",
                must_exist=True)


def _env(args, **extra) -> dict:
    env = {"THESIS_REPRO_FIGURES": str(args.figures), "THESIS_REPRO_RESULTS": str(args.results)}
    if getattr(args, "scale", None):
        env["THESIS_REPRO_SCALE"] = args.scale
    if getattr(args, "workers", None):
        env["THESIS_REPRO_WORKERS"] = str(args.workers)
    if getattr(args, "scheduler", None):
        env["THESIS_REPRO_SCHEDULER"] = args.scheduler
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _say(*a):
    print(*a, flush=True)


def _check_scheduler(address):
    if address == "local":
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise UsageError("--scheduler needs dask.distributed: pip install "
                             "'thesis_repro[dask]'") from None
        return
    try:
        from dask.distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask.distributed: pip install 'thesis_repro[dask]'") from None
    try:
        kw = ({"scheduler_file": address} if address.endswith(".json") and os.path.exists(address)
              else {"address": address})
        c = Client(timeout="10s", **kw)
        c.close()
    except Exception as exc:  # noqa: BLE001
        raise UsageError(f"cannot reach dask scheduler {address!r}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def _figure_files(fig: Path) -> dict:
    if not fig.is_dir():
        return {}
    return {p.name: p.stat().st_mtime_ns for p in fig.iterdir()
            if p.name.startswith("fig_") and p.suffix in (".png", ".pdf", ".csv")}


def chapter_digest(chapter: Path, scale: str, package_dir=None) -> str:
    """SHA-256 of the scale, the chapter's source and every .py of the package.

    Parameters
    ----------
    chapter : Path
        Chapter script.
    scale : {"quick", "paper"}
        Scale of the run.
    package_dir : str or Path, optional
        Package folder (default: this package).

    Returns
    -------
    str
        64 hex digits.
    """
    h = hashlib.sha256(scale.encode())
    pkg = Path(package_dir) if package_dir is not None else PACKAGE_DIR
    for f in [Path(chapter)] + sorted(pkg.rglob("*.py")):
        h.update((f.relative_to(pkg).as_posix() if f.is_relative_to(pkg) else f.name).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _run_chapters(chapters, args, env, label="", *, cache=False) -> list:
    """Execute chapters in order.  With ``cache``, a chapter whose source, package sources and
    scale are unchanged since a successful run, and whose notebook and figures are all still
    there, is not executed again (``--rerun`` forces it)."""
    from thesis_repro.app.runner import execute_chapter
    runs = []
    fig = Path(args.figures)
    cdir = Path(args.results) / "_chapters"
    for i, ch in enumerate(chapters, 1):
        nb = fig / f"{ch.stem}.ipynb"
        digest = chapter_digest(ch, args.scale) if cache else None
        if digest is not None:      # the chapter prints the stored verdicts: they are an input too
            vs = Path(args.results) / "_validation" / "summary.json"
            if vs.exists():
                digest = hashlib.sha256((digest + hashlib.sha256(vs.read_bytes()).hexdigest())
                                        .encode()).hexdigest()
        rec_path = cdir / f"{ch.stem}.json"
        if cache and not getattr(args, "rerun", False) and rec_path.exists():
            try:
                old = json.loads(rec_path.read_text())
            except ValueError:
                old = {}
            if (old.get("digest") == digest and old.get("ok") and nb.exists()
                    and all((fig / f).exists() for f in old.get("figures", []))):
                _say(f"[{i}/{len(chapters)}] {label}{ch.stem}: unchanged since {old.get('time')}, "
                     f"notebook and {len(old.get('figures', []))} figure files kept (--rerun to "
                     "execute again)")
                runs.append({**old["run"], "cached": True})
                continue
        _say(f"[{i}/{len(chapters)}] {label}{ch.stem} ...")
        before = _figure_files(fig)
        run = execute_chapter(ch, nb, env=env, timeout=args.timeout)
        if not run.ok:
            run.error = _failure_text(run, args.timeout)
        after = _figure_files(fig)
        run.figures = sorted(f for f, t in after.items() if before.get(f) != t)
        _say(f"    {'ok' if run.ok else 'FAILED'} in {run.seconds:.1f} s"
             + (f": {run.error}" if run.error else "")
             + f"; {len(run.figures) // 3 if run.figures else 0} figures -> {run.notebook}")
        runs.append(run.as_dict())
        if cache:
            cdir.mkdir(parents=True, exist_ok=True)
            atomic.write_text(rec_path, json.dumps(
                {"digest": digest, "ok": run.ok, "figures": run.figures,
                 "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "run": run.as_dict()}, indent=1))
    return runs


def source_digest(validation_dir: Path, scale: str, package_dir=None) -> str:
    """SHA-256 of the scale and every .py of the package, the validation suite and conftest.py
    beside it: the validation verdicts are reused only while this is unchanged.

    Parameters
    ----------
    validation_dir : Path
        Folder of the validation suite.
    scale : {"quick", "paper"}
        Scale of the run.
    package_dir : str or Path, optional
        Package folder (default: this package).

    Returns
    -------
    str
        64 hex digits.
    """
    h = hashlib.sha256(scale.encode())
    pkg = Path(package_dir) if package_dir is not None else PACKAGE_DIR
    files = sorted(pkg.rglob("*.py")) + sorted(Path(validation_dir).rglob("*.py"))
    conf = Path(validation_dir).parent / "conftest.py"
    if conf.exists():
        files.append(conf)
    for f in files:
        h.update(str(f.name).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def run_validation(validation_dir: Path, args, *, only_claims=None, keyword=None) -> dict:
    """Run pytest on ``validation_dir`` with the claims plugin; write and return the summary.

    Parameters
    ----------
    validation_dir : Path
        Folder of the validation suite.
    args : argparse.Namespace
        Options of the verb (``results``, ``scale``, ``workers``, ...).
    only_claims : list of str, optional
        Run only the tests of these claims (a partial run).
    keyword : str, optional
        pytest ``-k`` expression (a partial run).

    Returns
    -------
    dict
        The summary (:func:`thesis_repro.app.report.build_summary`) with ``pytest_exit`` and
        ``partial``; a partial run is written to ``partial.json``, a full one to
        ``summary.json``.

    Raises
    ------
    RuntimeError
        If pytest did not run the suite.
    """
    from thesis_repro.app.report import build_summary, read_claims
    partial = bool(only_claims or keyword)
    vdir = Path(args.results) / "_validation"
    vdir.mkdir(parents=True, exist_ok=True)
    claims_path, outcomes_path = vdir / "claims.jsonl", vdir / "outcomes.json"
    for p in (claims_path, outcomes_path):
        if p.exists():
            p.unlink()
    env = {**settings.environ(), **_env(args), "THESIS_REPRO_CLAIMS": str(claims_path),
           "THESIS_REPRO_OUTCOMES": str(outcomes_path)}
    if only_claims:
        env["THESIS_REPRO_ONLY_CLAIMS"] = ",".join(only_claims)
    cmd = [sys.executable, "-m", "pytest", str(validation_dir), "-q", "--tb=short",
           "-p", "thesis_repro.app.report", "-p", "no:cacheprovider"]
    if keyword:
        cmd += ["-k", keyword]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=str(Path(validation_dir).parent), env=env)
    seconds = time.perf_counter() - t0
    outcomes = json.loads(outcomes_path.read_text()) if outcomes_path.exists() else None
    if outcomes is None and proc.returncode not in (0, 5):
        raise RuntimeError(f"the validation suite did not run (pytest exit code {proc.returncode})")
    if partial and proc.returncode == 5:          # pytest: no test collected
        sel = " and ".join(x for x in (f"--only {','.join(only_claims)}" if only_claims else "",
                                       f"-k {keyword!r}" if keyword else "") if x)
        raise UsageError(f"{sel} selects no test of the validation suite {validation_dir}")
    summary = build_summary(outcomes, read_claims(claims_path), args.figures, scale=args.scale)
    summary["seconds"] = seconds
    summary["pytest_exit"] = proc.returncode
    summary["digest"] = source_digest(validation_dir, args.scale)
    summary["only_claims"] = only_claims
    summary["keyword"] = keyword
    summary["partial"] = partial
    # a partial run never replaces the full verdicts that `reproduce` and `report` reuse
    name = "partial.json" if partial else "summary.json"
    atomic.write_text(vdir / name, json.dumps(summary, indent=1))
    return summary


def _print_table(summary):
    from thesis_repro.app.report import claim_text
    rows = [("claim", "verdict", "measured", "tolerance")]
    for cid, e in summary["claims"].items():
        meas, tol = claim_text(e)
        rows.append((cid, e["verdict"], meas or "-", tol or "-"))
    w0 = max(len(r[0]) for r in rows)
    w1 = min(max(len(r[1]) for r in rows), 30)
    for r in rows:
        meas = r[2] if len(r[2]) <= 70 else r[2][:67] + "..."
        tol = r[3] if len(r[3]) <= 50 else r[3][:47] + "..."
        _say(f"{r[0]:<{w0}}  {r[1][:w1]:<{w1}}  {meas:<70}  {tol}")


def _write_book(args, summary, runs) -> bool:
    """index.html and one page per executed chapter, beside the figures (thesis_repro.app.book)."""
    from thesis_repro.app.book import write_book
    try:
        index = write_book(args.figures, summary, runs)
    except Exception as exc:  # noqa: BLE001 - the figures and report are written already
        _say(f"book: FAILED: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        return False
    _say(f"book: {index}")
    return True


def _write_report(args, summary, chapters=None, timings=None):
    from thesis_repro.app.report import write_report
    out = Path(args.report).resolve() if getattr(args, "report", None) else Path(args.figures)
    md, html = write_report(summary, out, args.figures, chapters=chapters, timings=timings)
    _say(f"report: {md}  {html}")
    return md, html


# --------------------------------------------------------------------------------------------
# verbs
# --------------------------------------------------------------------------------------------
def cmd_reproduce(args) -> int:
    """``thesis-repro reproduce``: the validation suite, then every chapter as a notebook (they
    print the stored verdicts), Chapter 5 and the report.
    """
    from thesis_repro.app.report import build_summary, is_partial, load_summary
    from thesis_repro.app.runner import LAST, chapter_prefix, discover_chapters, select_chapters
    t_all = time.perf_counter()
    chdir = _chapters_dir(args)
    vdir = None if args.no_validate else _validation_dir(args)
    try:
        chapters = select_chapters(discover_chapters(chdir), args.only)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.scheduler:
        _check_scheduler(args.scheduler)
    Path(args.figures).mkdir(parents=True, exist_ok=True)
    Path(args.results).mkdir(parents=True, exist_ok=True)
    main = [c for c in chapters if chapter_prefix(c) != LAST]
    last = [c for c in chapters if chapter_prefix(c) == LAST]
    env = _env(args)
    _say(f"thesis-repro reproduce: scale={args.scale}, {len(chapters)} chapters from {chdir}, "
         f"results in {args.results}, figures in {args.figures}")
    # validation first: the chapters print the verdicts and numbers of the stored claim records
    t0 = time.perf_counter()
    summary = None
    if vdir is not None:
        old = load_summary(args.results)
        digest = source_digest(vdir, args.scale)
        if (old is not None and not args.revalidate and old.get("digest") == digest
                and not is_partial(old)):
            _say(f"validation: sources unchanged since its run of {old.get('time')} at scale "
                 f"{args.scale}: verdicts reused (--revalidate to rerun)")
            summary = old
        else:
            _say(f"validation: pytest {vdir} ...")
            summary = run_validation(vdir, args)
    t_valid = time.perf_counter() - t0
    t0 = time.perf_counter()
    runs = _run_chapters(main, args, env, cache=True)
    t_chapters = time.perf_counter() - t0
    runs += _run_chapters(last, args, env, label="(conclusions) ")   # always: reads the verdicts
    if summary is None:
        summary = load_summary(args.results) or build_summary(None, [], args.figures,
                                                              scale=args.scale)
    timings = {"chapters": t_chapters, "validation": t_valid,
               "total": time.perf_counter() - t_all}
    _write_report(args, summary, runs, timings)
    book_ok = _write_book(args, summary, runs)
    log = {"scale": args.scale, "chapters": runs, "timings": timings,
           "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic.write_text(Path(args.results) / "_reproduce.json", json.dumps(log, indent=1))
    failed = [r["name"] for r in runs if not r["ok"]]
    bad_claims = [c for c, e in summary["claims"].items() if e["verdict"].startswith("FAIL")]
    _say("chapter times [s]: " + ", ".join(
        f"{r['name'].split('_')[0]} {'kept' if r.get('cached') else format(r['seconds'], '.1f')}"
        for r in runs) + f"; validation {t_valid:.1f}")
    _say(f"done in {timings['total']:.1f} s: {len(runs) - len(failed)}/{len(runs)} chapters ok"
         + (f" (failed: {', '.join(failed)})" if failed else "")
         + (f"; failing claims: {', '.join(bad_claims)}" if bad_claims else ""))
    return 1 if failed or bad_claims or not book_ok or (
        summary.get("pytest_exit") not in (None, 0, 5)) else 0


def cmd_figures(args) -> int:
    """``thesis-repro figures``: re-run the chapters from stored results only (no computing)."""
    from thesis_repro.app.report import load_summary
    from thesis_repro.app.runner import discover_chapters, select_chapters
    chdir = _chapters_dir(args)
    try:
        chapters = select_chapters(discover_chapters(chdir), args.only)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    Path(args.figures).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = _run_chapters(chapters, args, _env(args, THESIS_REPRO_NO_COMPUTE=1))
    failed = [r["name"] for r in runs if not r["ok"]]
    _say("chapter times [s]: " + ", ".join(f"{r['name'].split('_')[0]} {r['seconds']:.1f}"
                                           for r in runs))
    summary = load_summary(args.results)
    if summary is not None:
        args.report = None
        _write_report(args, summary, runs, {"figures": time.perf_counter() - t0})
    book_ok = _write_book(args, summary, runs)
    _say(f"figures regenerated in {time.perf_counter() - t0:.1f} s: "
         f"{len(runs) - len(failed)}/{len(runs)} chapters ok"
         + (f" (failed: {', '.join(failed)}; run `thesis-repro reproduce` for missing results)"
            if failed else ""))
    return 1 if failed or not book_ok else 0


def cmd_validate(args) -> int:
    """``thesis-repro validate``: run the validation suite and print the claims' verdicts."""
    from thesis_repro.app.report import CLAIMS
    vdir = _validation_dir(args)
    if args.only:
        bad = [c for c in args.only if c not in CLAIMS]
        if bad:
            raise UsageError(f"unknown claim id(s) {', '.join(bad)} (expected C1..C22)")
    summary = run_validation(vdir, args, only_claims=args.only, keyword=args.keyword)
    shown = dict(summary)
    if args.only:
        shown["claims"] = {c: e for c, e in summary["claims"].items() if c in args.only}
    _print_table(shown)
    if summary["partial"]:
        _say(f"partial run (--only/-k): verdicts in {Path(args.results) / '_validation'}"
             "/partial.json; the full verdicts (summary.json) and the report are unchanged")
    else:
        _write_report(args, summary)
    _say(f"validation took {summary['seconds']:.1f} s (pytest exit code {summary['pytest_exit']})")
    return 0 if summary["pytest_exit"] in (0, 5) else 1


def cmd_bench(args) -> int:
    """``thesis-repro bench``: run the benchmark suite (or read its JSON) and print a summary."""
    from thesis_repro.app import bench
    machine = bench.machine_description()
    rc = 0
    if args.from_json:
        jpath = Path(args.from_json)
        if not jpath.is_file():
            raise UsageError(f"benchmark JSON {str(jpath)!r} does not exist")
        machine = {}      # describe the machine of the JSON (its machine_info), not this one
        t0 = time.perf_counter()
    else:
        from thesis_repro.app.runner import default_dir
        bdir = _dir(args.benchmarks if args.benchmarks else default_dir("tests/benchmarks"),
                    "benchmarks", must_exist=True)
        out = Path(args.results).resolve() / "_bench"
        out.mkdir(parents=True, exist_ok=True)
        jpath = out / "benchmark.json"
        if jpath.exists():
            jpath.unlink()
        cmd = [sys.executable, "-m", "pytest", str(bdir), "-q", "--benchmark-only",
               f"--benchmark-json={jpath}", "-p", "no:cacheprovider", "-p", "no:randomly"]
        if args.keyword:
            cmd += ["-k", args.keyword]
        if args.cpu_time:
            cmd += ["--benchmark-timer=time.process_time"]
        env = settings.environ()
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        machine["load_before"] = machine.pop("load")
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=str(bdir.parent), env=env)
        try:
            machine["load_after"] = os.getloadavg()
        except OSError:
            pass
        if not jpath.exists():
            _say(f"no benchmark results (pytest exit code {proc.returncode})")
            return 0 if proc.returncode == 5 else 1
        rc = 0 if proc.returncode in (0, 5) else 1
    try:
        summary = bench.summarise(jpath)
    except (ValueError, json.JSONDecodeError) as exc:
        raise UsageError(f"{jpath}: not a pytest-benchmark JSON ({exc})") from None
    _say(bench.format_text(summary))
    if args.markdown:
        md = atomic.write_text(args.markdown, bench.format_markdown(summary, machine) + "\n")
        _say(f"markdown summary: {md}")
    _say(f"{len(summary['records'])} benchmarks in {time.perf_counter() - t0:.1f} s; "
         f"raw data: {jpath}")
    return rc


def cmd_notebook(args) -> int:
    """``thesis-repro notebook CHAPTER``: execute one chapter into an ``.ipynb`` with outputs."""
    from thesis_repro.app.runner import execute_chapter, resolve_chapter
    chdir = _chapters_dir(args)
    try:
        ch = resolve_chapter(args.chapter, chdir)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else Path(args.figures) / f"{ch.stem}.ipynb"
    run = execute_chapter(ch, out, env=_env(args), timeout=args.timeout)
    if not run.ok:
        run.error = _failure_text(run, args.timeout)
    _say(f"{ch.stem}: {'ok' if run.ok else 'FAILED'} in {run.seconds:.1f} s"
         + (f": {run.error}" if run.error else "") + f" -> {run.notebook}")
    return 0 if run.ok else 1


def cmd_report(args) -> int:
    """``thesis-repro report``: rewrite report.md / report.html from the last validation summary."""
    from thesis_repro.app.report import load_summary
    summary = load_summary(args.results)
    if summary is None:
        raise UsageError(f"no validation summary in {args.results}/_validation "
                         "(run `thesis-repro validate` or `reproduce` first)")
    log = Path(args.results) / "_reproduce.json"
    runs = timings = None
    if log.exists():
        d = json.loads(log.read_text())
        runs, timings = d.get("chapters"), d.get("timings")
    _write_report(args, summary, runs, timings)
    return 0


def cmd_results(args) -> int:
    """``thesis-repro results``: list (and verify) the records of the result store."""
    from thesis_repro.store.records import Store
    st = Store(args.results)
    if args.clean:
        _say(f"removed {st.clean()} temporary files")
    if args.repack:
        r = st.repack()
        _say(f"repacked {r['records']} records ({r['bytes_before'] / 1e6:.1f} -> "
             f"{r['bytes_after'] / 1e6:.1f} MB), {r['skipped']} left as they were")
    names = st.names()
    if not names:
        _say(f"no records in {st.root}")
        return 0
    bad = 0
    foreign = []
    corrupt = []
    _say(f"{'unit':<32} {'records':>7} {'corrupt':>7} {'total [s]':>10} {'per unit [s]':>12}")
    for name in names:
        keys = st.keys(name)
        walls, ncor, nrec = [], 0, 0
        for k in keys:
            try:
                meta = json.loads(st.paths(name, k)[1].read_text())
            except (OSError, ValueError):
                meta = None
            if isinstance(meta, dict) and "schema" not in meta:
                continue            # some other program's JSON file, not a store record
            nrec += 1
            ok, reason = (False, "sidecar unreadable") if meta is None else (
                st.verify(name, k) if args.verify else (True, "ok"))
            if not ok:
                ncor += 1
                corrupt.append(f"{name}/{k}: {reason}")
                continue
            if meta.get("wall_time_s") is not None:
                walls.append(float(meta["wall_time_s"]))
        if nrec == 0:
            foreign.append(name)
            continue
        bad += ncor
        tot = sum(walls)
        per = tot / len(walls) if walls else float("nan")
        _say(f"{name:<32} {nrec:>7} {ncor if args.verify else '-':>7} {tot:>10.1f} {per:>12.2f}")
    if foreign:
        _say(f"folders without store records (caches of other code): {', '.join(foreign)}")
    for line in corrupt:
        _say(f"corrupt (never used; recomputed by `thesis-repro reproduce`): {line}")
    return 1 if bad else 0


VERBS = {"reproduce": cmd_reproduce, "figures": cmd_figures, "validate": cmd_validate,
         "bench": cmd_bench, "notebook": cmd_notebook, "report": cmd_report, "results": cmd_results,
         "analyze": cmd_analyze}


def main(argv=None) -> int:
    """Entry point of ``thesis-repro``; returns the exit code (module docstring).

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 success, 1 something failed, 2 bad input, 130 interrupted.
    """
    parser = build_parser()
    import signal

    from thesis_repro.app import runner

    def _terminate(signum, frame):          # Ctrl-C, or a batch scheduler's SIGTERM
        runner.INTERRUPTED[0] = True
        raise KeyboardInterrupt

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, _terminate)
        except ValueError:                  # not the main thread (e.g. embedded use)
            pass
    runner.INTERRUPTED[0] = False
    try:
        return _main(parser, argv)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _main(parser, argv) -> int:
    try:
        args = parser.parse_args(argv)
        if args.verb is None:
            raise UsageError(f"a verb is required ({', '.join(VERBS)}); see thesis-repro --help")
        for attr in ("results", "figures"):
            if hasattr(args, attr):
                setattr(args, attr, _dir(getattr(args, attr), attr))
        _check_paths(args)
        return VERBS[args.verb](args)
    except UsageError as exc:
        print(f"thesis-repro: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:            # a path that became unusable during the run: one line
        print(f"thesis-repro: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, asyncio.CancelledError):
        print("thesis-repro: interrupted (stored results are kept; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
