"""Chapter computations through the result store: :func:`cached` (one store record per call).

A chapter that computes directly wraps its heavy call::

    results = cached("ch2_verlet", {"scale": SCALE}, va.run_chapter2, SCALE)

The first time, ``va.run_chapter2(SCALE)`` runs and its value is written as one record of the
:class:`~thesis_repro.store.records.Store` (``<results>/ch2_verlet/<key>.npz`` + ``.json``); later calls
(a second ``thesis-repro reproduce``, ``thesis-repro figures``) load it.  With
``THESIS_REPRO_NO_COMPUTE=1`` a missing record raises :class:`~thesis_repro.store.records.NotComputedError`
naming the unit — never a silent computation.

Encoding of the value (no pickle: the arrays load with ``allow_pickle=False``).  Arrays go to the
``.npz`` as ``a0, a1, ...``; the structure is JSON in the sidecar's ``scalars["tree"]``:

=================================  =========================================================
value                              JSON node
=================================  =========================================================
None, bool, int, str, finite float  itself
non-finite float                   ``{"__float__": "nan" | "inf" | "-inf"}``
numpy array                        ``{"__array__": "a3"}``
numpy scalar                       ``{"__array__": "a3", "scalar": true}`` (0-d array)
list                               list
tuple                              ``{"__tuple__": [...]}``
dict                               ``{"__dict__": [[key node, value node], ...]}`` (in order)
dataclass / namedtuple of the      ``{"__dataclass__": "thesis_repro.mod:Class", "fields": {...}}``
package                            (restored field by field, ``__post_init__`` not rerun)
:class:`~thesis_repro.Packing`     ``{"__packing__": "pk0_"}`` (arrays of
                                   :func:`thesis_repro.kernel.packing.packing_arrays`, prefix pk0_)
=================================  =========================================================

Anything else (functions, arbitrary objects, classes outside ``thesis_repro``) raises
ValueError at the first save, so a chapter cannot store what it could not read back.
"""
from __future__ import annotations

import dataclasses
import importlib
import math

import numpy as np

from thesis_repro.kernel.packing import packing_arrays, packing_from_arrays
from thesis_repro.store.records import NotComputedError, Record, Store, UnitResult

__all__ = ["cached", "encode", "decode", "NotComputedError"]

#: bump to invalidate every record written by :func:`cached` (encoding change)
ENCODING = 1


class _Encoder:
    def __init__(self):
        self.arrays = {}

    def _array(self, a, scalar=False):
        key = f"a{len(self.arrays)}"
        a = np.asarray(a)
        if a.dtype.hasobject:
            raise ValueError("cannot store an object array")
        self.arrays[key] = a
        return {"__array__": key, "scalar": True} if scalar else {"__array__": key}

    def __call__(self, v):
        from thesis_repro.kernel.packing import Packing
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, np.ndarray):
            return self._array(v)
        if isinstance(v, np.generic):
            return self._array(v, scalar=True)
        if isinstance(v, int):
            return int(v)
        if isinstance(v, float):
            if math.isfinite(v):
                return float(v)
            return {"__float__": "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")}
        if isinstance(v, Packing):
            prefix = f"pk{len(self.arrays)}_"
            for k, a in packing_arrays(v, prefix).items():
                self.arrays[k] = np.asarray(a)
            return {"__packing__": prefix}
        if isinstance(v, tuple) and hasattr(v, "_fields"):          # namedtuple
            return self._object(v, {f: getattr(v, f) for f in v._fields})
        if isinstance(v, tuple):
            return {"__tuple__": [self(x) for x in v]}
        if isinstance(v, list):
            return [self(x) for x in v]
        if isinstance(v, dict):          # pairs keep the insertion order (the sidecar's JSON
            return {"__dict__": [[self(k), self(x)] for k, x in v.items()]}   # sorts keys)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return self._object(v, {f.name: getattr(v, f.name) for f in dataclasses.fields(v)})
        raise ValueError(f"cannot store a value of type {type(v).__module__}."
                         f"{type(v).__qualname__} (see thesis_repro.store.cached for what is stored)")

    def _object(self, v, fields):
        cls = type(v)
        if not cls.__module__.startswith("thesis_repro"):
            raise ValueError(f"cannot store {cls.__module__}.{cls.__qualname__}: only dataclasses "
                             "and namedtuples of thesis_repro are restored")
        return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {k: self(x) for k, x in fields.items()}}


def encode(value) -> tuple[dict, object]:
    """``(arrays, tree)`` of a value (module docstring); raises ValueError for what is not stored.

    Parameters
    ----------
    value : object
        Numbers, strings, None, arrays, packings, lists, tuples, dicts, and dataclasses or
        namedtuples of the package, nested.

    Returns
    -------
    arrays : dict of str -> ndarray
        The arrays, stored in the npz.
    tree : object
        JSON-able structure that refers to them.

    Raises
    ------
    ValueError
        For a value the encoding does not cover.
    """
    enc = _Encoder()
    tree = enc(value)
    return enc.arrays, tree


#: Where the classes named by records written before the package was split into layers
#: now live (former flat module -> its module in a layer), so those records stay readable.
_FORMER = {
    'thesis_repro._threads': 'thesis_repro.analysis._threads',
    'thesis_repro.analysis': 'thesis_repro.app.analyze',
    'thesis_repro.appendix_studies': 'thesis_repro.studies.appendices',
    'thesis_repro.aqs': 'thesis_repro.protocols.aqs',
    'thesis_repro.atlas': 'thesis_repro.studies.appX_atlas',
    'thesis_repro.atomic': 'thesis_repro.kernel.atomic',
    'thesis_repro.bench': 'thesis_repro.app.bench',
    'thesis_repro.book': 'thesis_repro.app.book',
    'thesis_repro.cached': 'thesis_repro.store.cached',
    'thesis_repro.ch3': 'thesis_repro.studies.ch3_spectra',
    'thesis_repro.ch4_linear': 'thesis_repro.studies.appJ_g0',
    'thesis_repro.ch4_runs': 'thesis_repro.studies.ch4_aqs',
    'thesis_repro.cli': 'thesis_repro.app.cli',
    'thesis_repro.contacts': 'thesis_repro.analysis.contacts',
    'thesis_repro.estimators': 'thesis_repro.studies.estimators',
    'thesis_repro.fd': 'thesis_repro.analysis.fd',
    'thesis_repro.figures': 'thesis_repro.app.figures',
    'thesis_repro.forces': 'thesis_repro.kernel.forces',
    'thesis_repro.geometry': 'thesis_repro.kernel.geometry',
    'thesis_repro.guards': 'thesis_repro.kernel.guards',
    'thesis_repro.integrate': 'thesis_repro.kernel.integrate',
    'thesis_repro.interchange': 'thesis_repro.store.interchange',
    'thesis_repro.matrices': 'thesis_repro.analysis.matrices',
    'thesis_repro.model': 'thesis_repro.kernel.model',
    'thesis_repro.modes': 'thesis_repro.analysis.modes',
    'thesis_repro.neighbors': 'thesis_repro.kernel.neighbors',
    'thesis_repro.packing': 'thesis_repro.kernel.packing',
    'thesis_repro.paper': 'thesis_repro.app.paper',
    'thesis_repro.precursor': 'thesis_repro.studies.appG_precursor',
    'thesis_repro.printed': 'thesis_repro.analysis.printed',
    'thesis_repro.protocols': 'thesis_repro.protocols.prepare',
    'thesis_repro.rattlers': 'thesis_repro.analysis.rattlers',
    'thesis_repro.relaxers': 'thesis_repro.protocols.relax',
    'thesis_repro.report': 'thesis_repro.app.report',
    'thesis_repro.rigidity': 'thesis_repro.analysis.rigidity',
    'thesis_repro.runner': 'thesis_repro.app.runner',
    'thesis_repro.scales': 'thesis_repro.studies.scales',
    'thesis_repro.settings': 'thesis_repro.store.settings',
    'thesis_repro.shear': 'thesis_repro.protocols.shear',
    'thesis_repro.store': 'thesis_repro.store.records',
    'thesis_repro.sweep': 'thesis_repro.store.sweep',
    'thesis_repro.verlet_accuracy': 'thesis_repro.studies.verlet_accuracy',
    'thesis_repro.verlet_errors': 'thesis_repro.studies.verlet_errors',
    'thesis_repro.verlet_orders': 'thesis_repro.studies.verlet_orders',
    'thesis_repro.verlet_reference': 'thesis_repro.studies.verlet_reference',
}


def _class(path: str):
    mod, _, qual = path.partition(":")
    mod = _FORMER.get(mod, mod)
    if not mod.startswith("thesis_repro"):
        raise ValueError(f"refusing to restore class {path!r} outside thesis_repro")
    obj = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def decode(tree, arrays):
    """Inverse of :func:`encode`.

    Parameters
    ----------
    tree : object
        The JSON structure written by :func:`encode`.
    arrays : mapping of str -> ndarray
        The stored arrays.

    Returns
    -------
    object
        The value.

    Raises
    ------
    ValueError
        For a malformed tree or a class outside the package.
    """
    if tree is None or isinstance(tree, (bool, int, float, str)):
        return tree
    if isinstance(tree, list):
        return [decode(x, arrays) for x in tree]
    if not isinstance(tree, dict) or len(tree) == 0:
        raise ValueError(f"malformed stored node {tree!r}")
    if "__array__" in tree:
        a = arrays[tree["__array__"]]
        return a[()] if tree.get("scalar") else a
    if "__float__" in tree:
        return float(tree["__float__"])
    if "__tuple__" in tree:
        return tuple(decode(x, arrays) for x in tree["__tuple__"])
    if "__map__" in tree:        # first records of encoding 1 (str keys; order not kept)
        return {k: decode(x, arrays) for k, x in tree["__map__"].items()}
    if "__dict__" in tree:
        return {_hashable(decode(k, arrays)): decode(x, arrays) for k, x in tree["__dict__"]}
    if "__packing__" in tree:
        p = tree["__packing__"]
        return packing_from_arrays({k: v for k, v in arrays.items() if k.startswith(p)}, p)
    if "__dataclass__" in tree:
        cls = _class(tree["__dataclass__"])
        fields = {k: decode(x, arrays) for k, x in tree["fields"].items()}
        if isinstance(cls, type) and issubclass(cls, tuple):        # namedtuple
            return cls(**fields)
        obj = cls.__new__(cls)
        for k, x in fields.items():
            object.__setattr__(obj, k, x)
        return obj
    raise ValueError(f"malformed stored node with keys {sorted(tree)}")


def _hashable(k):
    return k.item() if isinstance(k, np.generic) else k


def cached(name: str, params: dict, fn, *args, store: Store | None = None, status=None,
           **kwargs):
    """``fn(*args, **kwargs)``, computed once and stored as the record ``(name, params)``.

    Parameters
    ----------
    name : str
        Unit name (store folder), e.g. ``"ch2_verlet"``.
    params : dict
        Everything the value depends on (scale, sizes, seeds, ...); JSON-able
        (:func:`thesis_repro.store.records.canonical`).  The key is their hash.
    fn : callable
        The computation; its return value must be encodable (module docstring).
    *args, **kwargs
        Passed to ``fn`` (not part of the key: ``params`` must determine the value).
    store : Store, optional
        Default ``Store()`` (``THESIS_REPRO_RESULTS`` or ``./results``).
    status : callable, optional
        ``status(value) -> dict`` convergence status written to the sidecar.

    Returns
    -------
    The value (decoded from the record when it was stored).

    Raises
    ------
    NotComputedError
        If the record is missing and ``THESIS_REPRO_NO_COMPUTE`` is set.
    ValueError
        If the value cannot be encoded (nothing is written then).
    """
    st = store if store is not None else Store()
    full = {"encoding": ENCODING, **params}

    def unit(_params):
        value = fn(*args, **kwargs)
        arrays, tree = encode(value)
        return UnitResult(arrays=arrays, scalars={"tree": tree},
                          status=dict(status(value)) if status is not None else {})

    rec: Record = st.get_or_compute(name, full, unit)
    return decode(rec.scalars["tree"], rec.arrays)
