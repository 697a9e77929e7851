"""Run settings: the one module of the package that reads the environment.

``thesis-repro`` turns its options into the variables below and starts every chapter notebook
and the validation suite with them, so a chapter kernel sees the options of the command that
started it.  Library functions take these choices as arguments (``store=``, ``workers=``,
``scheduler=``, ``outdir=``, ...); only where an argument is not given do they ask the function
here.  Each function reads its variable when it is called (a test's or a kernel's environment
is seen as it is then) and rejects a bad value with a one-line ``ValueError`` naming the
variable and its allowed values.

=============================  ==============================================================
variable                       meaning (function)
=============================  ==============================================================
THESIS_REPRO_RESULTS           result store root, default ``./results`` (:func:`results_root`)
THESIS_REPRO_FIGURES           figure / notebook folder, default ``./figures``
                               (:func:`figures_dir`)
THESIS_REPRO_SCALE             ``quick`` (default) or ``paper`` (:func:`scale`)
THESIS_REPRO_NO_COMPUTE        1/yes/true: read the store only, never compute
                               (:func:`compute_enabled`)
THESIS_REPRO_WORKERS           worker processes of a sweep, integer >= 1 (:func:`workers`)
THESIS_REPRO_SCHEDULER         Dask scheduler address, scheduler file or ``local``
                               (:func:`scheduler`)
THESIS_REPRO_FIGURE_CHECK      ``warn`` (default), ``error`` or ``off`` (:func:`figure_check`)
THESIS_REPRO_PROGRESS          progress file of the chapter runner (:func:`progress_file`)
THESIS_REPRO_CLAIMS            claim records file of the validation run (:func:`claims_file`)
THESIS_REPRO_OUTCOMES          test outcomes file of the validation run
                               (:func:`outcomes_file`)
THESIS_REPRO_ONLY_CLAIMS       comma-separated claims the validation run keeps
                               (:func:`only_claims`)
THESIS_REPRO_CHAPTERS,         folders of the chapter scripts, the validation suite and the
THESIS_REPRO_VALIDATION, ...   benchmarks (:func:`folder`)
CI                             set: no progress bars on a terminal (:func:`in_ci`)
PYTEST_CURRENT_TEST            the running test, named in claim records (:func:`current_test`)
=============================  ==============================================================
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

SCALES = ("quick", "paper")
FIGURE_CHECK_MODES = ("warn", "error", "off")
_TRUE = ("1", "yes", "true")

__all__ = ["SCALES", "FIGURE_CHECK_MODES", "get", "environ", "overriding", "results_root",
           "figures_dir", "scale", "compute_enabled", "workers", "scheduler", "figure_check",
           "progress_file", "claims_file", "outcomes_file", "only_claims", "folder", "in_ci",
           "current_test"]


def get(name: str, default: str | None = None) -> str | None:
    """Raw value of the environment variable ``name``.

    Parameters
    ----------
    name : str
        The variable.
    default : str, optional
        Returned when the variable is unset or empty.

    Returns
    -------
    str or None
        The value, or ``default``.
    """
    v = os.environ.get(name)
    return v if v else default


def environ() -> dict:
    """A copy of the whole environment (for starting a subprocess: a notebook kernel, pytest).

    Returns
    -------
    dict
        ``{name: value}``.
    """
    return dict(os.environ)


@contextlib.contextmanager
def overriding(**values):
    """Set environment variables for the duration of a block.

    The previous values are restored afterwards.

    Parameters
    ----------
    **values
        ``{name: value}``; a value is converted with ``str``, ``None`` unsets the variable.

    Yields
    ------
    None
        Control to the block, with the variables set.
    """
    old = {k: os.environ.get(k) for k in values}
    try:
        for k, v in values.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = str(v)
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def results_root() -> Path:
    """``THESIS_REPRO_RESULTS`` or ``./results`` (not created).

    Returns
    -------
    Path
        The result store root.
    """
    return Path(get("THESIS_REPRO_RESULTS", "results"))


def figures_dir() -> Path:
    """``THESIS_REPRO_FIGURES`` or ``./figures`` (not created).

    Returns
    -------
    Path
        The figure / notebook folder.
    """
    return Path(get("THESIS_REPRO_FIGURES", "figures"))


def scale(default: str = "quick") -> str:
    """``THESIS_REPRO_SCALE``: 'quick' or 'paper'.

    Parameters
    ----------
    default : str
        The scale when the variable is unset.

    Returns
    -------
    str
        ``"quick"`` or ``"paper"``.

    Raises
    ------
    ValueError
        For any other value, e.g. ``THESIS_REPRO_SCALE=huge``.
    """
    s = get("THESIS_REPRO_SCALE", default)
    if s not in SCALES:
        raise ValueError(f"THESIS_REPRO_SCALE must be 'quick' or 'paper', got {s!r}")
    return s


def compute_enabled() -> bool:
    """Whether the store may compute missing records.

    False when ``THESIS_REPRO_NO_COMPUTE`` is 1, yes or true (any case); True when unset,
    empty, 0, no or false.

    Returns
    -------
    bool
        True if records may be computed.

    Raises
    ------
    ValueError
        For any other value.
    """
    v = (get("THESIS_REPRO_NO_COMPUTE", "") or "").strip().lower()
    if v in _TRUE:
        return False
    if v in ("", "0", "no", "false"):
        return True
    raise ValueError(f"THESIS_REPRO_NO_COMPUTE must be 1/yes/true or 0/no/false, got {v!r}")


def workers() -> int | None:
    """``THESIS_REPRO_WORKERS`` as an integer >= 1, or None when unset.

    Returns
    -------
    int or None
        The number of worker processes of a sweep.

    Raises
    ------
    ValueError
        If it is not an integer >= 1.
    """
    w = get("THESIS_REPRO_WORKERS")
    if w is None or not w.strip():
        return None
    try:
        n = int(w)
    except ValueError:
        raise ValueError(f"THESIS_REPRO_WORKERS must be an integer >= 1, got {w!r}") from None
    if n < 1:
        raise ValueError(f"THESIS_REPRO_WORKERS must be an integer >= 1, got {n}")
    return n


def scheduler() -> str | None:
    """``THESIS_REPRO_SCHEDULER``, or None when unset.

    Returns
    -------
    str or None
        A Dask scheduler address, scheduler file or 'local'.
    """
    s = get("THESIS_REPRO_SCHEDULER")
    return s.strip() if s and s.strip() else None


def figure_check() -> str:
    """``THESIS_REPRO_FIGURE_CHECK``: 'warn' (default), 'error' or 'off'.

    Returns
    -------
    str
        The mode.

    Raises
    ------
    ValueError
        For any other value.
    """
    mode = get("THESIS_REPRO_FIGURE_CHECK", "warn")
    if mode not in FIGURE_CHECK_MODES:
        raise ValueError(f"THESIS_REPRO_FIGURE_CHECK must be 'warn', 'error' or 'off', "
                         f"got {mode!r}")
    return mode


def progress_file() -> str | None:
    """``THESIS_REPRO_PROGRESS``: the runner's progress file inside a chapter kernel, or None.

    Returns
    -------
    str or None
        The path.
    """
    return get("THESIS_REPRO_PROGRESS")


def claims_file() -> str | None:
    """``THESIS_REPRO_CLAIMS``: where the validation run appends its claim records, or None.

    Returns
    -------
    str or None
        The path.
    """
    return get("THESIS_REPRO_CLAIMS")


def outcomes_file() -> str | None:
    """``THESIS_REPRO_OUTCOMES``: where the validation run writes its test outcomes, or None.

    Returns
    -------
    str or None
        The path.
    """
    return get("THESIS_REPRO_OUTCOMES")


def only_claims() -> list[str]:
    """``THESIS_REPRO_ONLY_CLAIMS`` split at commas (empty list when unset).

    Returns
    -------
    list of str
        The claim names, stripped.
    """
    return [c.strip() for c in (get("THESIS_REPRO_ONLY_CLAIMS", "") or "").split(",")
            if c.strip()]


def folder(kind: str) -> Path | None:
    """``THESIS_REPRO_<KIND>`` (``/`` read as ``_``; e.g. ``THESIS_REPRO_CHAPTERS``), or None.

    Parameters
    ----------
    kind : str
        The folder's kind, e.g. ``"chapters"``, ``"validation"``.

    Returns
    -------
    Path or None
        The folder, or None when the variable is unset.
    """
    v = get(f"THESIS_REPRO_{kind.upper().replace('/', '_')}")
    return Path(v) if v else None


def in_ci() -> bool:
    """True when ``CI`` is set (continuous integration: no terminal progress bars).

    Returns
    -------
    bool
        Whether ``CI`` is set.
    """
    return bool(get("CI"))


def current_test() -> str | None:
    """The pytest node id of the running test (``PYTEST_CURRENT_TEST`` without its phase).

    Returns
    -------
    str or None
        The node id, or None outside a test.
    """
    return (get("PYTEST_CURRENT_TEST", "") or "").rsplit(" (", 1)[0] or None
