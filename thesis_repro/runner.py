"""Chapters as notebooks: discovery, ordering, execution (jupytext -> nbclient).

Chapters are jupytext percent scripts ``chapters/<prefix>_<topic>.py`` with prefixes ``ch2``,
``ch3``, ``appA`` ... ``appJ``, ``ch4``, ``ch5``.  They run in the thesis's reading order of
dependencies: ch2, ch3, appA-appE (Chapter 3's appendices), ch4, appF-appJ (Chapter 4's), other
chapters alphabetically, and ch5 (conclusions, which reads the validation summary) last.

A chapter reads its configuration from the environment:

``THESIS_REPRO_SCALE``    ``quick`` | ``paper``
``THESIS_REPRO_FIGURES``  figure output folder
``THESIS_REPRO_RESULTS``  result store / cache folder
``THESIS_REPRO_WORKERS``, ``THESIS_REPRO_SCHEDULER``   executor of sweeps (:mod:`thesis_repro.sweep`)
``THESIS_REPRO_NO_COMPUTE=1``  only stored results may be used (``thesis-repro figures``)

The kernel is started with the *current* interpreter (``sys.executable -m ipykernel_launcher``),
so no kernelspec needs to be installed and a fresh virtual environment works as it is.
"""
from __future__ import annotations

import asyncio
import atexit
import contextlib
import os
import signal
import threading
import re
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

_ORDER = (["ch2", "ch3"] + [f"app{c}" for c in "ABCDE"] + ["ch4"]
          + [f"app{c}" for c in "FGHIJ"])
_PREFIX = re.compile(r"^(ch\d+|app[A-Z])(?=_|$)")
LAST = "ch5"
INTERRUPTED = [False]   # set by the command's SIGINT/SIGTERM handler


def chapter_prefix(path) -> str | None:
    """``ch3`` for ``ch3_hertz_jacobian_dos.py``; None if the name has no chapter prefix."""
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
    """The checkout holding the package (for the default chapters/ and validation/ folders)."""
    return Path(__file__).resolve().parent.parent


def default_dir(kind: str) -> Path:
    """``chapters``/``validation``/``tests/benchmarks`` folder: env ``THESIS_REPRO_<KIND>``, else
    ``./<kind>`` if it exists, else the one beside the package."""
    env = os.environ.get(f"THESIS_REPRO_{kind.upper().replace('/', '_')}")
    if env:
        return Path(env)
    here = Path(kind)
    if here.is_dir():
        return here
    return repo_root() / kind


def discover_chapters(directory) -> list[Path]:
    """Chapter scripts ``*.py`` of ``directory`` (not starting with '_' or '.'), ordered."""
    d = Path(directory)
    if not d.is_dir():
        raise ValueError(f"chapters folder {str(d)!r} does not exist")
    files = [p for p in d.glob("*.py") if not p.name.startswith(("_", "."))]
    return sorted(files, key=_rank)


def select_chapters(chapters, only=None) -> list[Path]:
    """Filter by a list of names: prefixes (``ch3``, ``appD``) or stems.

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
    """A chapter given as a path, a stem or a prefix."""
    p = Path(name)
    if p.suffix == ".py" and p.is_file():
        return p
    return select_chapters(discover_chapters(directory), [str(name)])[0]


@dataclass
class ChapterRun:
    """Outcome of one chapter execution."""

    name: str
    path: str
    ok: bool
    seconds: float
    notebook: str | None = None
    error: str = ""
    figures: list = field(default_factory=list)

    def as_dict(self):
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
    """The chapter as a notebook (jupytext), with a first cell defining ``__file__``."""
    import jupytext
    import nbformat
    nb = jupytext.read(str(path))
    cell = nbformat.v4.new_code_cell(
        f"# injected by thesis-repro: the chapter's path, as when run as a script\n"
        f"__file__ = {str(Path(path).resolve())!r}")
    cell.metadata["tags"] = ["injected-parameters"]
    nb.cells.insert(0, cell)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


def execute_chapter(path, notebook_out=None, *, env: dict | None = None, timeout: float = 1800,
                    cwd=None) -> ChapterRun:
    """Execute a chapter script as a notebook and save the executed ``.ipynb``.

    Parameters
    ----------
    path : path
        The jupytext percent script.
    notebook_out : path, optional
        Where to write the executed notebook (written also when a cell fails, with the error).
    env : dict, optional
        Extra environment variables for the kernel (on top of ``os.environ``).
    timeout : float
        Limit for the whole notebook [s] (each cell gets what is left of it).
    cwd : path, optional
        Working directory of the kernel; default the parent of the chapters folder.

    Returns
    -------
    ChapterRun
        ``ok`` False with the error's last line in ``error`` if a cell raised or time ran out
        (no allow-errors: execution stops at the first failing cell).
    """
    import nbformat
    from nbclient import NotebookClient

    if not (timeout > 0):
        raise ValueError(f"timeout must be > 0 seconds, got {timeout}")
    path = Path(path)
    cwd = Path(cwd) if cwd is not None else path.resolve().parent.parent
    full_env = {**os.environ, **(env or {})}
    full_env.setdefault("MPLBACKEND", "Agg")
    nb = chapter_notebook(path)
    deadline = time.monotonic() + timeout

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
    try:
        client.execute(env=full_env, cwd=str(cwd))
        ok = True
    except BaseException as exc:  # noqa: BLE001 - reported per chapter
        if INTERRUPTED[0] or isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise KeyboardInterrupt from None   # stopped by the user / scheduler, not a failure
        ok = False
        error = _one_line_error(exc)
    finally:
        for sig, h in handlers.items():       # nbclient resets them to the defaults
            if h is not None:
                signal.signal(sig, h)
    seconds = time.perf_counter() - t0
    if notebook_out is not None:
        notebook_out = Path(notebook_out)
        notebook_out.parent.mkdir(parents=True, exist_ok=True)
        tmp = notebook_out.with_name(f".tmp-{notebook_out.name}")
        nbformat.write(nb, str(tmp))
        os.replace(tmp, notebook_out)
    return ChapterRun(name=path.stem, path=str(path), ok=ok, seconds=seconds,
                      notebook=None if notebook_out is None else str(notebook_out), error=error)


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
           "chapter_prefix", "ChapterRun", "default_dir", "repo_root", "chapter_notebook"]
