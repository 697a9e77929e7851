"""Chapters as notebooks: discovery, ordering, execution (jupytext -> nbclient).

Chapters are jupytext percent scripts ``chapters/<prefix>_<topic>.py`` with prefixes ``ch2``,
``ch3``, ``appA`` ... ``appJ``, ``ch4``, ``ch5``.  They run in the thesis's reading order of
dependencies: ch2, ch3, appA-appE (Chapter 3's appendices), ch4, appF-appJ (Chapter 4's), other
chapters alphabetically, and ch5 (conclusions, which reads the validation summary) last.

A chapter reads its configuration from the environment:

``THESIS_REPRO_SCALE``    ``quick`` | ``paper``
``THESIS_REPRO_FIGURES``  figure output folder
``THESIS_REPRO_RESULTS``  result store / cache folder
``THESIS_REPRO_WORKERS``, ``THESIS_REPRO_SCHEDULER``   executor of sweeps (:mod:`thesis_repro.store.sweep`)
``THESIS_REPRO_NO_COMPUTE=1``  only stored results may be used (``thesis-repro figures``)
``THESIS_REPRO_FIGURE_CHECK``  ``warn`` | ``error`` | ``off`` (:func:`thesis_repro.app.figures.check_figure`)

Set by :func:`execute_chapter` for the kernel: ``THESIS_REPRO_FIGURES`` (the chapter's staging
folder) and ``THESIS_REPRO_PROGRESS`` (the file its progress bars report to).

The kernel is started with the *current* interpreter (``sys.executable -m ipykernel_launcher``),
so no kernelspec needs to be installed and a fresh virtual environment works as it is.

A failed execution never replaces good output: the chapter writes its figures into a private
staging folder inside the figure folder, and only a chapter that ran to its end has them (and its
executed notebook) moved into place; a failed one leaves the previous figures and notebook as
they were, writes its notebook with the traceback as ``<chapter>.failed.ipynb`` and is reported
as failed.

Progress: tqdm bars inside the kernel (the package's own, e.g. ``ch3.run(progress=True)``, and
:func:`progress` in a chapter) report to a small file instead of the notebook; while a chapter
runs for more than a few seconds the runner shows them on the terminal with rate and ETA per
unit, under a bar of the chapter's cells.  Quiet when stderr is not a terminal or ``CI`` is set.
"""
from __future__ import annotations

import asyncio
import atexit
import contextlib
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from thesis_repro.kernel import atomic
from thesis_repro.store import settings

_ORDER = (["ch2", "ch3"] + [f"app{c}" for c in "ABCDE"] + ["ch4"]
          + [f"app{c}" for c in "FGHIJ"])
_PREFIX = re.compile(r"^(ch\d+|app[A-Z])(?=_|$)")
LAST = "ch5"
INTERRUPTED = [False]   # set by the command's SIGINT/SIGTERM handler
PROGRESS_DELAY_S = 3.0  # a chapter shorter than this shows no progress bar


def chapter_prefix(path) -> str | None:
    """``ch3`` for ``ch3_hertz_jacobian_dos.py``; None if the name has no chapter prefix.

    Parameters
    ----------
    path : str or Path
        Chapter script.

    Returns
    -------
    str or None
    """
    m = _PREFIX.match(Path(path).stem)
    return m.group(1) if m else None


def _rank(path):
    p = chapter_prefix(path)
    stem = Path(path).stem
    if p == LAST:
        return (3, 0, stem)
    if p in _ORDER:
        return (0, _ORDER.index(p), stem)
    return (1, 0, stem)


def repo_root() -> Path:
    """The checkout holding the package (for the default chapters/ and validation/ folders).

    Returns
    -------
    Path
    """
    return Path(__file__).resolve().parents[2]


def default_dir(kind: str) -> Path:
    """The ``chapters``/``validation``/``tests/benchmarks`` folder.

    Parameters
    ----------
    kind : str
        ``"chapters"``, ``"validation"`` or ``"tests/benchmarks"``.

    Returns
    -------
    Path
        env ``THESIS_REPRO_<KIND>`` (:func:`thesis_repro.store.settings.folder`), else
        ``./<kind>`` if it exists, else the one beside the package.
    """
    env = settings.folder(kind)
    if env is not None:
        return env
    here = Path(kind)
    if here.is_dir():
        return here
    return repo_root() / kind


def discover_chapters(directory) -> list[Path]:
    """Chapter scripts ``*.py`` of ``directory`` (not starting with '_' or '.'), ordered.

    Parameters
    ----------
    directory : str or Path
        The chapters folder.

    Returns
    -------
    list of Path
        In reading order (ch2, ch3, appA-E, ch4, appF-J, other scripts, then ch5).

    Raises
    ------
    ValueError
        If the folder does not exist.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ValueError(f"chapters folder {str(d)!r} does not exist")
    files = [p for p in d.glob("*.py") if not p.name.startswith(("_", "."))]
    return sorted(files, key=_rank)


def select_chapters(chapters, only=None) -> list[Path]:
    """Filter by a list of names: prefixes (``ch3``, ``appD``) or stems.

    Parameters
    ----------
    chapters : list of Path
        Chapter scripts (:func:`discover_chapters`).
    only : list of str, optional
        Names to keep; None or empty keeps all.

    Returns
    -------
    list of Path
        In reading order.

    Raises
    ------
    ValueError
        If a name matches no chapter (the message lists the available ones).
    """
    if not only:
        return list(chapters)
    out = []
    for name in only:
        hits = [c for c in chapters if c.stem == name or chapter_prefix(c) == name]
        if not hits:
            avail = ", ".join(chapter_prefix(c) or c.stem for c in chapters) or "none"
            raise ValueError(f"no chapter named {name!r} (available: {avail})")
        out += [h for h in hits if h not in out]
    return sorted(out, key=_rank)


def resolve_chapter(name, directory) -> Path:
    """A chapter given as a path, a stem or a prefix.

    Parameters
    ----------
    name : str or Path
        Path of a script, or a stem or prefix of one in ``directory``.
    directory : str or Path
        The chapters folder.

    Returns
    -------
    Path
    """
    p = Path(name)
    if p.suffix == ".py" and p.is_file():
        return p
    return select_chapters(discover_chapters(directory), [str(name)])[0]


@dataclass
class ChapterRun:
    """Outcome of one chapter execution.

    Attributes
    ----------
    name : str
        Chapter stem.
    path : str
        Script executed.
    ok : bool
        True when every cell ran.
    seconds : float
        Wall time of the execution [s].
    notebook : str or None
        Executed notebook written.
    error : str
        First line of the error, "" when ok.
    figures : list of str
        Figure files the chapter wrote.
    """

    name: str
    path: str
    ok: bool
    seconds: float
    notebook: str | None = None
    error: str = ""
    figures: list = field(default_factory=list)

    def as_dict(self):
        """The fields as a JSON-able dict.

        Returns
        -------
        dict
        """
        return dict(self.__dict__)


def _kernel_manager_class():
    from jupyter_client.kernelspec import KernelSpec
    from jupyter_client.manager import AsyncKernelManager

    class ThisPythonKernelManager(AsyncKernelManager):
        """Starts ipykernel with the interpreter running thesis-repro (no kernelspec needed),
        talking over IPC sockets in a private temporary folder (local only, no TCP port)."""

        def __init__(self, **kwargs):
            import tempfile
            self._ipc_dir = tempfile.TemporaryDirectory(prefix="thesis-repro-kernel-")
            kwargs.setdefault("transport", "ipc")
            kwargs.setdefault("ip", os.path.join(self._ipc_dir.name, "k"))
            super().__init__(**kwargs)

        @property
        def kernel_spec(self):
            return KernelSpec(argv=[sys.executable, "-m", "ipykernel_launcher", "-f",
                                    "{connection_file}"],
                              display_name=f"Python {sys.version_info[0]} (thesis_repro)",
                              language="python", metadata={})

    return ThisPythonKernelManager


def chapter_notebook(path):
    """The chapter as a notebook (jupytext), with a first cell defining ``__file__`` (and sending
    tqdm bars to the runner's progress file when it runs under :func:`execute_chapter`).

    Parameters
    ----------
    path : str or Path
        Chapter script (jupytext percent format).

    Returns
    -------
    nbformat.NotebookNode
    """
    import jupytext
    import nbformat
    nb = jupytext.read(str(path))
    cell = nbformat.v4.new_code_cell(
        f"# injected by thesis-repro: the chapter's path, as when run as a script\n"
        f"__file__ = {str(Path(path).resolve())!r}\n"
        "import thesis_repro.app.runner as _thesis_repro_runner\n"
        "_forwarded = _thesis_repro_runner.forward_progress()")
    cell.metadata["tags"] = ["injected-parameters"]
    nb.cells.insert(0, cell)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


# --------------------------------------------------------------------------------------------
# progress: kernel side (tqdm -> JSON file) and runner side (JSON file -> tqdm on the terminal)
# --------------------------------------------------------------------------------------------
_OPEN_BARS: dict = {}
_BARS_LOCK = threading.Lock()


def _write_progress():
    path = settings.progress_file()
    if not path:
        return
    with _BARS_LOCK:
        bars = [dict(b) for b in _OPEN_BARS.values()]
    try:
        atomic.write_text(path, json.dumps(bars), fsync=False)   # read live, not kept
    except OSError:          # progress is a courtesy: never fail a chapter over it
        pass


def _file_tqdm_class():
    from tqdm.std import tqdm as std_tqdm

    class FileTqdm(std_tqdm):
        """tqdm whose display is a JSON line in ``THESIS_REPRO_PROGRESS`` (read by the runner),
        not text in the notebook."""

        def __init__(self, *a, **kw):
            kw.pop("delay", None)
            if kw.get("disable") is None:     # tqdm's "auto" would disable on a non-terminal
                kw["disable"] = False
            if not kw["disable"]:
                kw["file"] = open(os.devnull, "w")   # noqa: SIM115 - closed in close()
            super().__init__(*a, **kw)

        def display(self, msg=None, pos=None):
            if self.disable:
                return True
            d = self.format_dict
            with _BARS_LOCK:
                _OPEN_BARS[id(self)] = {"id": id(self), "desc": str(d.get("prefix") or ""),
                                        "n": d.get("n") or 0, "total": d.get("total"),
                                        "unit": str(d.get("unit") or "it"),
                                        "elapsed": float(d.get("elapsed") or 0.0)}
            _write_progress()
            return True

        def close(self):
            if getattr(self, "disable", True):
                return super().close()
            with _BARS_LOCK:
                _OPEN_BARS.pop(id(self), None)
            _write_progress()
            fp = self.fp
            super().close()
            with contextlib.suppress(Exception):
                fp.close()

    return FileTqdm


def forward_progress() -> bool:
    """Forward the package's progress bars of a chapter kernel to the runner.

    In a chapter kernel run by :func:`execute_chapter`: make ``tqdm.auto.tqdm`` (which the
    package's progress bars import when they start) report to the runner's progress file.

    Returns
    -------
    bool
        True if forwarding is on; False (and nothing done) outside such a kernel.
    """
    if not settings.progress_file():
        return False
    import warnings

    import tqdm as tqdm_pkg
    with warnings.catch_warnings():     # "IProgress not found": no widgets needed here
        warnings.simplefilter("ignore")
        import tqdm.auto
    cls = _file_tqdm_class()
    tqdm.auto.tqdm = cls
    tqdm_pkg.tqdm = cls
    with contextlib.suppress(ImportError):
        import tqdm.autonotebook
        tqdm.autonotebook.tqdm = cls
    return True


def progress_wanted() -> bool:
    """Should a chapter turn on the package's progress bars (``progress=`` arguments)?

    Returns
    -------
    bool
        True under :func:`execute_chapter` (they are forwarded to the runner) or in a script on
        a terminal outside CI.
    """
    return bool(settings.progress_file()) or (sys.stderr.isatty() and not settings.in_ci())


def progress(iterable=None, *, total=None, desc: str = "", unit: str = "it"):
    """A progress bar for a chapter's own long loop: forwarded to the runner's terminal under
    ``thesis-repro``; a plain tqdm bar on stderr when the chapter runs as a script on a terminal;
    silent otherwise.

    Parameters
    ----------
    iterable : iterable, optional
        What to iterate over.
    total : int, optional
        Number of items, when ``iterable`` has no length.
    desc : str
        Label of the bar.
    unit : str
        Name of one item.

    Returns
    -------
    tqdm.tqdm
    """
    from tqdm.auto import tqdm
    return tqdm(iterable, total=total, desc=desc, unit=unit, leave=False,
                disable=not progress_wanted())


def terminal_progress_enabled() -> bool:
    """Runner-side bars: only on a terminal and not in CI.

    Returns
    -------
    bool
        True if stderr is a terminal and ``CI`` is not set.
    """
    return sys.stderr.isatty() and not settings.in_ci()


def cell_seconds(nb, previous) -> list:
    """Seconds each cell of ``nb`` took in ``previous`` (an executed notebook recorded with
    nbclient's timing metadata), matched by source; None where unknown.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        Notebook about to be executed.
    previous : nbformat.NotebookNode or None
        The previously executed one.

    Returns
    -------
    list of float or None
        Seconds per cell [s].
    """
    import datetime as dt

    def dur(c):
        ex = c.get("metadata", {}).get("execution", {})
        try:
            t0 = dt.datetime.fromisoformat(ex["iopub.execute_input"].replace("Z", "+00:00"))
            t1 = dt.datetime.fromisoformat(ex["shell.execute_reply"].replace("Z", "+00:00"))
        except (KeyError, ValueError, AttributeError):
            return None
        return max((t1 - t0).total_seconds(), 0.0)

    by_source = {}
    for c in previous.get("cells", []):
        if c.get("cell_type") == "code":
            by_source.setdefault(c.get("source", ""), dur(c))
    return [by_source.get(c.source) if c.cell_type == "code" else 0.0 for c in nb.cells]


class _ProgressWatcher:
    """Runner side: after ``PROGRESS_DELAY_S`` seconds shows a bar of the chapter's cells (with
    the time left estimated from the same cells' times in the last executed notebook, when there
    is one) and one bar per open tqdm bar of the kernel (from the progress file), with rate and
    ETA per unit."""

    def __init__(self, name, ncells, path, enabled, poll=0.5, last_seconds=None):
        self.name, self.ncells, self.path = name, ncells, path
        self.enabled, self.poll = enabled, poll
        self.last = last_seconds
        self._cell_t0 = time.monotonic()
        self.cell = 0
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self._bars = {}
        self._cellbar = None
        self._thread = None

    def __enter__(self):
        if self.enabled:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for b in [self._cellbar, *self._bars.values()]:
            if b is not None:
                b.close()

    def _run(self):
        from tqdm import tqdm
        while not self._stop.wait(self.poll):
            if time.monotonic() - self.t0 < PROGRESS_DELAY_S:
                continue
            if self._cellbar is None:
                self._cellbar = tqdm(total=self.ncells, desc=self.name, unit="cell", leave=False,
                                     file=sys.stderr, position=0,
                                     bar_format="{desc}: cell {n_fmt}/{total_fmt} "
                                                "[{elapsed}{postfix}]")
                self._cellbar.start_t -= time.monotonic() - self.t0   # the chapter's elapsed time
            self._cellbar.n = self.cell
            left = self.seconds_left()
            if left is not None:
                m, s = divmod(int(round(left)), 60)
                self._cellbar.set_postfix_str(f"<~{m:02d}:{s:02d} left as in the last run",
                                              refresh=False)
            self._cellbar.refresh()
            try:
                with open(self.path) as fh:
                    state = json.load(fh)
            except (OSError, ValueError):
                state = []
            seen = set()
            for i, b in enumerate(state[:3]):
                key = (b["id"], b["desc"], b["total"])
                seen.add(key)
                bar = self._bars.get(key)
                if bar is None:
                    bar = self._bars[key] = tqdm(
                        total=b["total"], desc=f"  {b['desc'] or 'work'}", unit=b["unit"],
                        leave=False, file=sys.stderr, position=1 + i, initial=b["n"])
                    bar.start_t -= b["elapsed"]     # rate and ETA over the kernel's whole loop
                    bar.last_print_t = bar.start_t
                bar.update(b["n"] - bar.n)
            for key in [k for k in self._bars if k not in seen]:
                self._bars.pop(key).close()

    def set_cell(self, index):
        self.cell = index
        self._cell_t0 = time.monotonic()

    def seconds_left(self):
        """The last run's time of the cells not yet finished, less the current cell's time so
        far; None without a complete last run."""
        if not self.last or any(t is None for t in self.last[self.cell:]):
            return None
        in_cell = time.monotonic() - self._cell_t0
        return max(self.last[self.cell] - in_cell, 0.0) + sum(self.last[self.cell + 1:])


def _figure_dir_of(env, cwd) -> Path:
    d = Path(env.get("THESIS_REPRO_FIGURES", "figures")).expanduser()
    return d if d.is_absolute() else Path(cwd) / d


def _publish(staging: Path, dest: Path) -> list:
    """Move every file of ``staging`` into ``dest`` (atomic per file); names moved."""
    moved = []
    for f in sorted(staging.rglob("*")):
        if f.is_file():
            target = dest / f.relative_to(staging)
            atomic.move(f, target)
            moved.append(str(f.relative_to(staging)))
    return moved


def execute_chapter(path, notebook_out=None, *, env: dict | None = None, timeout: float = 1800,
                    cwd=None) -> ChapterRun:
    """Execute a chapter script as a notebook and save the executed ``.ipynb``.

    Parameters
    ----------
    path : path
        The jupytext percent script.
    notebook_out : path, optional
        Where to write the executed notebook.  Only a successful run writes it (and moves its
        figures from the staging folder into the figure folder); a failed run writes
        ``<name>.failed.ipynb`` beside it, with the traceback, and leaves the previous notebook
        and figures untouched.
    env : dict, optional
        Extra environment variables for the kernel (on top of this process's environment,
        :func:`thesis_repro.store.settings.environ`).
    timeout : float
        Limit for the whole notebook [s] (each cell gets what is left of it).
    cwd : path, optional
        Working directory of the kernel; default the parent of the chapters folder.

    Returns
    -------
    ChapterRun
        ``ok`` False with the error's last line in ``error`` if a cell raised or time ran out
        (no allow-errors: execution stops at the first failing cell); ``figures`` lists the
        files the run published into the figure folder.
    """
    import nbformat
    from nbclient import NotebookClient

    if not (timeout > 0):
        raise ValueError(f"timeout must be > 0 seconds, got {timeout}")
    path = Path(path)
    cwd = Path(cwd) if cwd is not None else path.resolve().parent.parent
    full_env = {**settings.environ(), **(env or {})}
    full_env.setdefault("MPLBACKEND", "Agg")
    fig_dir = _figure_dir_of(full_env, cwd)
    fig_dir.mkdir(parents=True, exist_ok=True)
    # figures go to a staging folder beside their destination (same filesystem: moves are atomic)
    staging = Path(tempfile.mkdtemp(prefix=f".tmp-{path.stem}-", dir=fig_dir))
    progress_dir = tempfile.mkdtemp(prefix="thesis-repro-progress-")
    progress_file = os.path.join(progress_dir, "progress.json")
    full_env["THESIS_REPRO_FIGURES"] = str(staging)
    full_env["THESIS_REPRO_PROGRESS"] = progress_file
    nb = chapter_notebook(path)
    deadline = time.monotonic() + timeout
    last = None
    if notebook_out is not None and Path(notebook_out).exists() and terminal_progress_enabled():
        with contextlib.suppress(Exception):
            last = cell_seconds(nb, nbformat.read(str(notebook_out), as_version=4))
    watcher = _ProgressWatcher(path.stem, len(nb.cells), progress_file,
                               terminal_progress_enabled(), last_seconds=last)

    class DeadlineClient(NotebookClient):
        @contextlib.asynccontextmanager
        async def async_setup_kernel(self, **kwargs):
            # nbclient installs SIGINT/SIGTERM handlers that kill the kernel; keep that, and
            # remember that the run was interrupted (not failed)
            async with super().async_setup_kernel(**kwargs):
                loop = asyncio.get_event_loop()

                def on_signal():
                    INTERRUPTED[0] = True
                    self._async_cleanup_kernel_future = asyncio.ensure_future(
                        self._async_cleanup_kernel())
                    atexit.unregister(self._cleanup_kernel)

                for sig in (signal.SIGINT, signal.SIGTERM):
                    try:
                        loop.add_signal_handler(sig, on_signal)
                    except (RuntimeError, ValueError):   # not the main thread
                        pass
                yield

        async def async_execute_cell(self, cell, cell_index, execution_count=None,
                                     store_history=True):
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"notebook time limit of {timeout:g} s exceeded")
            self.timeout = max(1, int(left))
            watcher.set_cell(cell_index)
            return await super().async_execute_cell(cell, cell_index, execution_count,
                                                    store_history)

    client = DeadlineClient(nb, kernel_name="python3", timeout=int(timeout),
                            kernel_manager_class=_kernel_manager_class(),
                            resources={"metadata": {"path": str(cwd)}}, allow_errors=False,
                            record_timing=True)
    t0 = time.perf_counter()
    error = ""
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    published = []
    try:
        try:
            with watcher:
                client.execute(env=full_env, cwd=str(cwd))
            ok = True
        except BaseException as exc:  # noqa: BLE001 - reported per chapter
            if INTERRUPTED[0] or isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise KeyboardInterrupt from None   # stopped by the user / scheduler
            ok = False
            error = _one_line_error(exc)
        finally:
            for sig, h in handlers.items():       # nbclient resets them to the defaults
                if h is not None:
                    signal.signal(sig, h)
        seconds = time.perf_counter() - t0
        written = None
        if notebook_out is not None:
            notebook_out = Path(notebook_out)
            notebook_out.parent.mkdir(parents=True, exist_ok=True)
            failed_nb = notebook_out.with_name(f"{notebook_out.stem}.failed.ipynb")
            written = notebook_out if ok else failed_nb
            with atomic.replacing(written) as tmp:
                nbformat.write(nb, str(tmp))
                if ok:
                    published = _publish(staging, fig_dir)
            if ok and failed_nb.exists():
                failed_nb.unlink()        # the failure it recorded is no longer the latest run
        elif ok:
            published = _publish(staging, fig_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(progress_dir, ignore_errors=True)
    return ChapterRun(name=path.stem, path=str(path), ok=ok, seconds=seconds,
                      notebook=None if written is None else str(written), error=error,
                      figures=published)


def _one_line_error(exc) -> str:
    from nbclient.exceptions import CellExecutionError
    if isinstance(exc, CellExecutionError):
        ename = getattr(exc, "ename", "") or "CellExecutionError"
        evalue = getattr(exc, "evalue", "") or ""
        return f"{ename}: {evalue}".strip().splitlines()[0][:500] if (ename or evalue) else \
            str(exc).strip().splitlines()[-1][:500]
    text = "".join(traceback.format_exception_only(exc)).strip()
    return (text.splitlines()[-1] if text else type(exc).__name__)[:500]


__all__ = ["discover_chapters", "select_chapters", "resolve_chapter", "execute_chapter",
           "chapter_prefix", "ChapterRun", "default_dir", "repo_root", "chapter_notebook",
           "progress", "progress_wanted", "forward_progress"]
