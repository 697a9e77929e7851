"""Result store: one record per computed unit (sample x parameter point), on a local folder.

A *unit* is a named computation (``name``, e.g. ``"ch3_dos"``) at one point of parameters
(``params``, a JSON-able dict that includes the seed).  Its record is two files::

    <root>/<name>/<key>.npz     arrays (numpy ``savez_compressed``, zlib-deflated; load with
                                ``allow_pickle=False``; records written with plain ``savez``
                                read the same and :meth:`Store.repack` deflates them)
    <root>/<name>/<key>.json    sidecar (schema below)

``key`` is the first 24 hex digits of the SHA-256 of the *canonical parameters*:
``json.dumps({"name": name, "params": canonical(params)}, sort_keys=True, separators=(",", ":"))``
where ``canonical`` turns tuples into lists, numpy scalars into Python numbers, non-finite floats
into the strings ``"inf"``, ``"-inf"``, ``"nan"`` and dataclasses (e.g. ``ContactModel``) into
their field dicts.  The same parameters give the same key on every machine.

Sidecar schema (``schema = "thesis_repro.store/2"``; plain JSON, no NaN/Infinity literals)::

    {
      "schema":   "thesis_repro.store/2",
      "name":     "ch3_dos",                 # unit name (folder)
      "key":      "3f2a...",                 # file stem, = hash of canonical params
      "params":   {...},                     # canonical parameters (what the key hashes)
      "seed":     1 | null,                  # params["seed"] if present
      "arrays":   {"omega": {"dtype": "<f8", "shape": [192]}, ...},
      "npz_sha256": "...",                   # SHA-256 of the .npz file's bytes
      "scalars":  {...},                     # small JSON results (numbers, strings, lists)
      "status":   {"converged": true, ...},  # convergence status of the unit's computation
      "wall_time_s": 12.3,                   # seconds the computation took
      "cpu_time_s": 12.1 | null,             # CPU seconds of the computing process
      "created":  "2026-12-14T09:00:00+00:00",
      "versions": {"thesis_repro": "0.1.0", "python": "3.11.7", "numpy": ..., "scipy": ...,
                   "numba": ...},
      "git_commit": "02641ef..." | null,     # commit of the package's checkout, "+dirty" if modified
      "host":     "machine name",
      "meta_sha256": "..."                   # SHA-256 of every other field (below)
    }

``meta_sha256`` is the SHA-256 of ``json.dumps(sidecar without meta_sha256, sort_keys=True,
separators=(",", ":"), allow_nan=False)``: every value of the sidecar (parameters, scalars,
status, provenance, and through ``npz_sha256`` every byte of the arrays) is under one checksum,
while the sidecar's whitespace is not (Python's JSON round-trips floats exactly, so the text
re-serialised from the parsed sidecar is the text that was hashed).

A record is *valid* only if the sidecar parses, has this schema, its ``meta_sha256`` matches,
its ``key`` matches the hash of its ``params``, the ``.npz`` exists with the SHA-256 recorded,
and the arrays listed are in it with the recorded dtype and shape.  Anything else is *corrupt*:
:meth:`Store.load` reports it (``None`` and a warning naming ``name/key`` and the reason),
:meth:`Store.get_or_compute` recomputes it, and with computing switched off it is refused
(:class:`NotComputedError` naming the record and why) — never used.

A sidecar of any other schema (e.g. ``thesis_repro.store/1``, written before the sidecar values
were hashed) is not a valid record: it is recomputed like a corrupt one (docs/store.md says
which stores stay readable).

Writes are atomic (:mod:`thesis_repro.kernel.atomic`): the ``.npz`` is written to a temporary file in
the same folder, flushed, fsync'ed and moved into place with ``os.replace``; then the sidecar
likewise.  The sidecar is
the commit point: a writer killed at any moment leaves either no sidecar (no record), the old
sidecar whose checksum no longer matches the new ``.npz`` (corrupt -> recomputed), or a complete
record.  Stray ``.tmp-*`` files are ignored and removed by :meth:`Store.clean`.

Folders and files of the root starting with ``_`` are not units: ``thesis-repro`` keeps there
the validation outcomes and summary (``_validation/``), benchmark data (``_bench/``) and the
log of the last ``reproduce`` (``_reproduce.json``).

Reading without the package::

    import json, numpy as np
    meta = json.load(open("results/ch3_dos/<key>.json"))
    arrays = np.load("results/ch3_dos/<key>.npz", allow_pickle=False)

Settings (:mod:`thesis_repro.store.settings`)
---------------------------------------
``THESIS_REPRO_RESULTS``  default root (``./results``), :func:`default_root`.
``THESIS_REPRO_NO_COMPUTE=1``  :meth:`Store.get_or_compute` raises :class:`NotComputedError`
instead of computing (``thesis-repro figures`` regenerates figures from stored results only);
``Store(compute=False)`` does the same for one store.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import io
import json
import math
import os
import platform
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from thesis_repro.store import settings
from thesis_repro.kernel.atomic import write_bytes as _atomic_write_bytes
# the one Packing serialiser, re-exported: records of packings are built with it
from thesis_repro.kernel.packing import packing_arrays, packing_from_arrays

SCHEMA = "thesis_repro.store/2"
KEY_LENGTH = 24
_NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


class NotComputedError(RuntimeError):
    """A unit is not in the store and computing is switched off (THESIS_REPRO_NO_COMPUTE=1)."""


class CorruptRecordWarning(UserWarning):
    """A stored record failed its checksum or schema check and is ignored."""


# --------------------------------------------------------------------------------------------
# canonical parameters and keys
# --------------------------------------------------------------------------------------------
def canonical(obj):
    """JSON-able canonical form of a parameter value (see module docstring).

    Parameters
    ----------
    obj : object
        A parameter value: None, bool, int, float, str, a dataclass instance, or lists, tuples
        and str-keyed dicts of them.

    Returns
    -------
    object
        Its canonical form: numpy scalars as Python numbers, tuples as lists, non-finite floats
        as "nan"/"inf"/"-inf", dataclasses as dicts of their init fields with ``__type__``.

    Raises
    ------
    ValueError
        For values that have no canonical form (arrays, sets, arbitrary objects, non-str keys).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise ValueError(f"parameter keys must be str, got {k!r}")
            out[k] = canonical(v)
        return out
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        d = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
             if f.init and not f.name.startswith("_")}
        return {"__type__": type(obj).__name__, **canonical(d)}
    raise ValueError(f"parameter value {obj!r} of type {type(obj).__name__} has no canonical "
                     "JSON form (use numbers, str, bool, None, lists, dicts or dataclasses)")


def check_name(name: str) -> str:
    """Validate a unit name (folder name): letters, digits, ``_ - .``, not starting with '.' or
    '_' (folders starting with '_' hold the command's own files: ``_validation``, ``_bench``).

    Parameters
    ----------
    name : str
        Unit name to check.

    Returns
    -------
    str
        ``name`` itself.

    Raises
    ------
    ValueError
        If the name has other characters or starts with '.' or '_'.
    """
    if not isinstance(name, str) or not name or name[0] in "._" or set(name) - _NAME_OK:
        raise ValueError(f"unit name must be a non-empty str of letters, digits, '_', '-', '.' "
                         f"not starting with '.' or '_', got {name!r}")
    return name


def unit_key(name: str, params: dict) -> str:
    """Hash of the canonical parameters: first 24 hex digits of SHA-256 (module docstring).

    Parameters
    ----------
    name : str
        Unit name (folder).
    params : dict
        Parameters of the unit, JSON-able (:func:`canonical`).

    Returns
    -------
    str
        24 lowercase hex digits.
    """
    check_name(name)
    if not isinstance(params, dict):
        raise ValueError(f"params must be a dict, got {type(params).__name__}")
    text = json.dumps({"name": name, "params": canonical(params)}, sort_keys=True,
                      separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH]


# --------------------------------------------------------------------------------------------
# provenance
# --------------------------------------------------------------------------------------------
_PROVENANCE = None


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        if rev.returncode != 0:
            return None
        commit = rev.stdout.strip()
        st = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no",
                             "--", "thesis_repro"], capture_output=True, text=True, timeout=10)
        if st.returncode == 0 and st.stdout.strip():
            commit += "+dirty"
        return commit
    except (OSError, subprocess.SubprocessError):
        return None


def provenance() -> dict:
    """Versions (package, python, numpy, scipy, numba), git commit and host; cached per process.

    Returns
    -------
    dict
        ``versions`` (module -> version string or None), ``git_commit`` (or None) and ``host``.
    """
    global _PROVENANCE
    if _PROVENANCE is None:
        from thesis_repro import __version__
        versions = {"thesis_repro": __version__, "python": platform.python_version(),
                    "numpy": np.__version__}
        for mod in ("scipy", "numba"):
            try:
                versions[mod] = __import__(mod).__version__
            except ImportError:  # pragma: no cover - both are dependencies
                versions[mod] = None
        _PROVENANCE = {"versions": versions, "git_commit": _git_commit(), "host": platform.node()}
    return _PROVENANCE


# --------------------------------------------------------------------------------------------
# records
# --------------------------------------------------------------------------------------------
@dataclass
class Record:
    """One stored unit: its arrays and sidecar metadata.

    Attributes
    ----------
    name, key : str
        Unit name and record key (:func:`unit_key`).
    params : dict
        Canonical parameters.
    arrays : dict of str -> ndarray
        The stored arrays (``record["x"]`` reads one).
    meta : dict
        The whole sidecar (module docstring); ``scalars``, ``status``, ``wall_time_s`` are
        shortcuts into it.
    """

    name: str
    key: str
    params: dict
    arrays: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def scalars(self) -> dict:
        """Small JSON results of the unit (``meta["scalars"]``)."""
        return self.meta.get("scalars", {})

    @property
    def status(self) -> dict:
        """Convergence status of the unit (``meta["status"]``)."""
        return self.meta.get("status", {})

    @property
    def wall_time_s(self) -> float | None:
        """Compute time of the unit [s], or None when not recorded."""
        return self.meta.get("wall_time_s")

    def __getitem__(self, item):
        return self.arrays[item]


@dataclass
class UnitResult:
    """What a unit computation returns: arrays, small JSON scalars and a convergence status.

    Attributes
    ----------
    arrays : dict of str -> array_like
        Numeric arrays stored in the npz.
    scalars : dict
        Small JSON-able results stored in the sidecar.
    status : dict
        Convergence status (e.g. ``converged``, ``residual``, ``iterations``).
    """

    arrays: dict = field(default_factory=dict)
    scalars: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)


def as_unit_result(value) -> UnitResult:
    """Accept a :class:`UnitResult`, a dict of arrays, or ``(arrays, scalars[, status])``.

    Parameters
    ----------
    value : UnitResult, dict or tuple
        What a unit function returned.

    Returns
    -------
    UnitResult

    Raises
    ------
    ValueError
        For any other shape of value.
    """
    if isinstance(value, UnitResult):
        return value
    if isinstance(value, dict):
        return UnitResult(arrays=value)
    if isinstance(value, tuple) and len(value) in (2, 3):
        return UnitResult(*value)
    raise ValueError("a unit must return a UnitResult, a dict of arrays, or "
                     f"(arrays, scalars[, status]); got {type(value).__name__}")


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def meta_digest(meta: dict) -> str:
    """SHA-256 of the sidecar's values without ``meta_sha256`` (module docstring).

    Parameters
    ----------
    meta : dict
        The sidecar.

    Returns
    -------
    str
        64 hex digits.
    """
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def default_root() -> Path:
    """The store root when none is given: ``THESIS_REPRO_RESULTS`` or ``./results``.

    Returns
    -------
    Path
        :func:`thesis_repro.store.settings.results_root` (not created).
    """
    return settings.results_root()


def compute_enabled() -> bool:
    """False when ``THESIS_REPRO_NO_COMPUTE`` is 1, yes or true.

    Returns
    -------
    bool
        :func:`thesis_repro.store.settings.compute_enabled`.

    Raises
    ------
    ValueError
        If the variable holds any other value.
    """
    return settings.compute_enabled()


class Store:
    """Records on a local folder (module docstring for the layout and the schema).

    Parameters
    ----------
    root : path, optional
        Folder of the store; default :func:`default_root` (``THESIS_REPRO_RESULTS`` or
        ``./results``).  Created on first write.
    compute : bool, optional
        Whether :meth:`get_or_compute` and the sweeps may compute a missing unit; default
        :func:`compute_enabled` (``THESIS_REPRO_NO_COMPUTE`` unset), asked at each call.
    """

    def __init__(self, root=None, *, compute: bool | None = None):
        self.root = Path(root) if root is not None else default_root()
        self.compute = compute
        self.computed = 0     # units computed by get_or_compute in this process
        self.loaded = 0       # units served from disk

    def __repr__(self):
        return f"Store({str(self.root)!r})"

    def computing(self) -> bool:
        """May a missing unit be computed?

        Returns
        -------
        bool
            ``compute`` if given, else :func:`compute_enabled`.
        """
        return compute_enabled() if self.compute is None else bool(self.compute)

    def checkpoint_path(self, name: str, params: dict) -> Path:
        """Where a long unit keeps its resumable checkpoint while it is computed.

        The unit removes it once its record is written; it is not a record.

        Parameters
        ----------
        name : str
            Unit name (folder).
        params : dict
            Parameters of the unit, JSON-able (:func:`canonical`).

        Returns
        -------
        Path
            ``<root>/_checkpoints/<name>/<key>.npz`` (written with
            :mod:`thesis_repro.kernel.atomic`, which creates the folder).
        """
        return self.root / "_checkpoints" / check_name(name) / f"{unit_key(name, params)}.npz"

    # paths ----------------------------------------------------------------------------------
    def paths(self, name: str, key: str) -> tuple[Path, Path]:
        """Paths of the npz and the JSON sidecar of one record.

        Parameters
        ----------
        name : str
            Unit name (folder).
        key : str
            Record key (:func:`unit_key`).

        Returns
        -------
        npz, sidecar : pathlib.Path
        """
        d = self.root / check_name(name)
        return d / f"{key}.npz", d / f"{key}.json"

    # write ----------------------------------------------------------------------------------
    def save(self, name: str, params: dict, arrays: dict | None = None, *, scalars=None,
             status=None, wall_time_s: float | None = None,
             cpu_time_s: float | None = None) -> Record:
        """Write one record atomically (npz, then the sidecar as commit point).

        Parameters
        ----------
        name : str
            Unit name (folder).
        params : dict
            Parameters of the unit, JSON-able (:func:`canonical`); include the seed.
        arrays : dict of str -> array_like
            Numeric arrays (no object dtype: they must load with ``allow_pickle=False``).
        scalars, status : dict, optional
            Small JSON results and the convergence status.
        wall_time_s : float, optional
            Compute time of the unit [s].
        cpu_time_s : float, optional
            CPU time of the process that computed the unit [s] (``time.process_time``).

        Returns
        -------
        Record
            The record as written.
        """
        key = unit_key(name, params)
        arrays = {} if arrays is None else dict(arrays)
        clean = {}
        for k, a in arrays.items():
            if not isinstance(k, str) or not k.isidentifier():
                raise ValueError(f"array names must be identifiers, got {k!r}")
            a = np.asarray(a)
            if a.dtype.hasobject:
                raise ValueError(f"array {k!r} has object dtype; only numeric/str arrays are stored")
            clean[k] = a
        scalars = canonical(dict(scalars or {}))
        status = canonical(dict(status or {}))
        npz, js = self.paths(name, key)
        npz.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        # deflated: eigenvalue and path arrays shrink 1.5-6x, so a store of the thesis's scale
        # can be shipped; reading costs ~2 ms per MB
        np.savez_compressed(buf, **clean)
        data = buf.getvalue()
        _atomic_write_bytes(npz, data)
        prov = provenance()
        cparams = canonical(params)
        meta = {
            "schema": SCHEMA, "name": name, "key": key, "params": cparams,
            "seed": cparams.get("seed"),
            "arrays": {k: {"dtype": a.dtype.str, "shape": list(a.shape)} for k, a in clean.items()},
            "npz_sha256": hashlib.sha256(data).hexdigest(),
            "scalars": scalars, "status": status,
            "wall_time_s": None if wall_time_s is None else float(wall_time_s),
            "cpu_time_s": None if cpu_time_s is None else float(cpu_time_s),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "versions": prov["versions"], "git_commit": prov["git_commit"], "host": prov["host"],
        }
        meta["meta_sha256"] = meta_digest(meta)
        text = json.dumps(meta, indent=1, sort_keys=True, allow_nan=False)
        _atomic_write_bytes(js, text.encode())
        return Record(name, key, cparams, clean, meta)

    # read -----------------------------------------------------------------------------------
    def verify(self, name: str, key: str) -> tuple[bool, str]:
        """Check one record: ``(True, "ok")``, ``(False, "missing")`` or ``(False, reason)``.

        Parameters
        ----------
        name : str
            Unit name (folder).
        key : str
            Record key (:func:`unit_key`).

        Returns
        -------
        ok : bool
        reason : str
        """
        ok, reason, _ = self._read(name, key)
        return ok, reason

    def _read(self, name, key, load_arrays=True):
        npz, js = self.paths(name, key)
        if not js.exists():
            return False, "missing", None
        try:
            meta = json.loads(js.read_text())
        except (OSError, ValueError) as exc:
            return False, f"sidecar unreadable ({exc.__class__.__name__})", None
        if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
            got = meta.get("schema") if isinstance(meta, dict) else None
            return False, f"schema is not {SCHEMA!r} (got {got!r})", None
        if "meta_sha256" not in meta:
            return False, "sidecar lacks 'meta_sha256'", None
        try:
            if meta_digest(meta) != meta["meta_sha256"]:
                return False, "sidecar values checksum mismatch (a value was edited)", None
        except (TypeError, ValueError):
            return False, "sidecar values not JSON-canonical", None
        for fld in ("name", "key", "params", "arrays", "npz_sha256"):
            if fld not in meta:
                return False, f"sidecar lacks {fld!r}", None
        try:
            if meta["key"] != key or unit_key(name, meta["params"]) != key or meta["name"] != name:
                return False, "key does not match the hash of the stored parameters", None
        except ValueError:
            return False, "stored parameters are not canonical", None
        if not npz.exists():
            return False, "arrays file missing", None
        try:
            data = npz.read_bytes()
        except OSError as exc:
            return False, f"arrays unreadable ({exc})", None
        if hashlib.sha256(data).hexdigest() != meta["npz_sha256"]:
            return False, "arrays checksum mismatch", None
        if not load_arrays:
            return True, "ok", None
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001 - any decode failure means corrupt
            return False, f"arrays undecodable ({exc.__class__.__name__})", None
        spec = meta["arrays"]
        if set(spec) != set(arrays):
            return False, "array names differ from the sidecar", None
        for k, s in spec.items():
            if arrays[k].dtype.str != s.get("dtype") or list(arrays[k].shape) != s.get("shape"):
                return False, f"array {k!r} dtype/shape differ from the sidecar", None
        return True, "ok", Record(name, key, meta["params"], arrays, meta)

    def lookup(self, name: str, params: dict) -> tuple[Record | None, str]:
        """``(record, "ok")``, ``(None, "missing")`` or ``(None, reason)`` for a corrupt one.

        Parameters
        ----------
        name : str
            Unit name (folder).
        params : dict
            Parameters of the unit, JSON-able (:func:`canonical`).

        Returns
        -------
        record : Record or None
        reason : str
        """
        key = unit_key(name, params)
        ok, reason, rec = self._read(name, key)
        return (rec if ok else None), reason

    def load(self, name: str, params: dict) -> Record | None:
        """The valid record of ``(name, params)`` or None (missing or corrupt; corrupt warns).

        Parameters
        ----------
        name : str
            Unit name (folder).
        params : dict
            Parameters of the unit, JSON-able (:func:`canonical`).

        Returns
        -------
        Record or None
        """
        key = unit_key(name, params)
        ok, reason, rec = self._read(name, key)
        if ok:
            return rec
        if reason != "missing":
            warnings.warn(f"store record {name}/{key} ignored: {reason}", CorruptRecordWarning,
                          stacklevel=2)
        return None

    def has(self, name: str, params: dict) -> bool:
        """True if a valid record exists (checksum verified).

        Parameters
        ----------
        name : str
            Unit name (folder).
        params : dict
            Parameters of the unit, JSON-able (:func:`canonical`).

        Returns
        -------
        bool
        """
        return self.verify(name, unit_key(name, params))[0]

    def get_or_compute(self, name: str, params: dict, fn, *args, label: str | None = None,
                       recompute: bool = False, **kwargs) -> Record:
        """Load the record of ``(name, params)`` or compute it with ``fn(params, *args, **kw)``.

        ``fn`` returns a :class:`UnitResult`, a dict of arrays, or ``(arrays, scalars[,
        status])``; its wall and CPU times are recorded.  A corrupt record is recomputed.
        ``label`` names the unit in the error message (default: name and parameters);
        ``recompute=True`` computes and overwrites the record even when a valid one exists.

        Parameters
        ----------
        name : str
            Unit name (folder).
        params : dict
            Parameters of the unit, JSON-able (:func:`canonical`).
        fn : callable
            The unit computation, called as ``fn(params, *args, **kwargs)``.
        *args, **kwargs
            Passed to ``fn`` (not part of the key: they must not change the result).
        label : str, optional
            Names the unit in the error message (default: name and parameters).
        recompute : bool
            Compute and overwrite the record even when a valid one exists.

        Returns
        -------
        Record
            The loaded or newly written record.

        Raises
        ------
        NotComputedError
            If the record is missing (or corrupt) and computing is off (:meth:`computing`).
        """
        rec, reason = (None, "recompute asked") if recompute else self.lookup(name, params)
        if rec is not None:
            self.loaded += 1
            return rec
        if not self.computing():
            if recompute:
                raise NotComputedError(f"{label or name} {canonical(params)} cannot be "
                                       "recomputed (THESIS_REPRO_NO_COMPUTE is set)")
            if reason != "missing":
                raise NotComputedError(
                    f"record {name}/{unit_key(name, params)} of the store {self.root} is corrupt "
                    f"({reason}) and is not used (THESIS_REPRO_NO_COMPUTE is set; run "
                    "`thesis-repro reproduce` to recompute it)")
            what = label or f"{name} {canonical(params)}"
            raise NotComputedError(f"{what} is not in the store {self.root} "
                                   "(THESIS_REPRO_NO_COMPUTE is set; run `thesis-repro reproduce`)")
        if reason not in ("missing", "recompute asked"):
            warnings.warn(f"store record {name}/{unit_key(name, params)} is corrupt ({reason}): "
                          "recomputed", CorruptRecordWarning, stacklevel=2)
        t0, c0 = time.perf_counter(), time.process_time()
        res = as_unit_result(fn(params, *args, **kwargs))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        self.computed += 1
        return self.save(name, params, res.arrays, scalars=res.scalars, status=res.status,
                         wall_time_s=wall, cpu_time_s=cpu)

    def keys(self, name: str) -> list[str]:
        """Keys of the sidecars present under ``name`` (not verified).

        Parameters
        ----------
        name : str
            Unit name (folder).

        Returns
        -------
        list of str
        """
        d = self.root / check_name(name)
        return sorted(p.stem for p in d.glob("*.json")) if d.is_dir() else []

    def names(self) -> list[str]:
        """Unit names present in the store.

        Returns
        -------
        list of str
        """
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(("_", ".")))

    def records(self, name: str):
        """Iterate over the valid records of ``name`` (corrupt ones warn and are skipped).

        Parameters
        ----------
        name : str
            Unit name (folder).

        Yields
        ------
        Record
        """
        for key in self.keys(name):
            ok, reason, rec = self._read(name, key)
            if ok:
                yield rec
            else:
                warnings.warn(f"store record {name}/{key} ignored: {reason}", CorruptRecordWarning,
                              stacklevel=2)

    def clean(self) -> int:
        """Remove stray temporary files left by killed writers, and finish an interrupted
        :meth:`repack`.

        A repack killed between replacing a record's ``.npz`` and its sidecar leaves the old
        arrays file beside it as ``<key>.npz.orig``; if the sidecar still names the old bytes,
        they are moved back (the record is valid again, uncompressed), otherwise the copy is
        removed.

        Returns
        -------
        int
            How many files were removed or restored.
        """
        n = 0
        if self.root.is_dir():
            for p in self.root.rglob(".tmp-*"):
                try:
                    p.unlink()
                    n += 1
                except OSError:
                    pass
            for orig in self.root.rglob("*.npz.orig"):
                npz = orig.with_suffix("")
                try:
                    meta = json.loads(npz.with_suffix(".json").read_text())
                    if meta.get("npz_sha256") == _sha256_file(orig):
                        os.replace(orig, npz)
                    else:
                        orig.unlink()
                    n += 1
                except (OSError, ValueError):
                    pass
        return n

    def repack(self, name: str | None = None) -> dict:
        """Rewrite the valid records whose arrays are stored uncompressed as deflated ``.npz``.

        The arrays are read back from the new bytes and compared with the old ones (equal to
        the bit, dtypes and shapes included) before anything is replaced; the sidecar keeps every
        value but ``npz_sha256`` and ``meta_sha256``, which are recomputed, so the record's
        parameters, provenance and CPU time are those of the computation.  Corrupt records are
        left as they are (``results --verify`` names them).  Until the sidecar is replaced the
        old arrays stay beside the record as ``<key>.npz.orig``, which :meth:`clean` restores
        if the repack is killed in between.

        Parameters
        ----------
        name : str, optional
            Only this unit's folder (default: every unit).

        Returns
        -------
        dict
            ``records`` rewritten, ``skipped`` (already deflated or corrupt), ``bytes_before``
            and ``bytes_after`` of the rewritten ``.npz`` files.
        """
        import zipfile
        names = [check_name(name)] if name is not None else self.names()
        out = dict(records=0, skipped=0, bytes_before=0, bytes_after=0)
        for nm in names:
            for key in self.keys(nm):
                npz, js = self.paths(nm, key)
                ok, _, rec = self._read(nm, key)
                if not ok:
                    out["skipped"] += 1
                    continue
                with zipfile.ZipFile(npz) as z:
                    if all(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist()):
                        out["skipped"] += 1
                        continue
                buf = io.BytesIO()
                np.savez_compressed(buf, **rec.arrays)
                data = buf.getvalue()
                with np.load(io.BytesIO(data), allow_pickle=False) as z:
                    back = {k: z[k] for k in z.files}
                if set(back) != set(rec.arrays) or any(
                        back[k].dtype != a.dtype or back[k].shape != a.shape
                        or back[k].tobytes() != a.tobytes() for k, a in rec.arrays.items()):
                    raise RuntimeError(f"repack of {nm}/{key}: arrays read back differ")
                meta = dict(rec.meta)
                meta["npz_sha256"] = hashlib.sha256(data).hexdigest()
                meta.pop("meta_sha256", None)
                meta["meta_sha256"] = meta_digest(meta)
                before = npz.stat().st_size
                orig = npz.with_name(npz.name + ".orig")
                if not orig.exists():
                    os.link(npz, orig)              # the old bytes survive a kill below
                _atomic_write_bytes(npz, data)
                _atomic_write_bytes(js, json.dumps(meta, indent=1, sort_keys=True,
                                                   allow_nan=False).encode())
                orig.unlink()
                out["records"] += 1
                out["bytes_before"] += before
                out["bytes_after"] += len(data)
        return out


__all__ = ["SCHEMA", "meta_digest", "Store", "Record", "UnitResult", "NotComputedError", "CorruptRecordWarning",
           "canonical", "unit_key", "provenance", "default_root", "compute_enabled",
           "packing_arrays", "packing_from_arrays"]

if __name__ == "__main__":  # pragma: no cover
    print(__doc__)
    sys.exit(0)
