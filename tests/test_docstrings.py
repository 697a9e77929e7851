"""Every public function, class and method of the package carries a numpy-style docstring.

What is checked, mechanically, on every module found by walking the package (subpackages
included, so the check follows the modules wherever they live):

* **Docstring.**  Every public callable defined in the module (name without a leading
  underscore; functions, numba-compiled functions, classes, and the methods, class methods,
  static methods and properties a public class defines itself) has a non-empty docstring.
* **Parameters.**  A function or method with parameters (``self`` and ``cls`` aside) has a
  ``Parameters`` section (or ``Other Parameters``) naming each one; ``*args`` and ``**kwargs``
  are named with or without their stars.  A class whose constructor it defines itself (an
  ``__init__``/``__new__`` in its body, a dataclass or a NamedTuple) names the constructor's
  parameters in the class docstring's ``Parameters`` or ``Attributes`` section, or in the
  ``__init__`` docstring.  An entry is a line ``name : type`` (or a bare ``name``, or
  ``a, b : type``) at the section's base indentation.  Documented names must be parameters of
  the signature (unless it takes ``**kwargs``), and the sections come in numpy's order
  (Parameters, Returns/Yields, Raises, Warns, See Also, Notes, References, Examples).
* **Returns.**  A function that returns something — a return annotation other than ``None``,
  or, without an annotation, a ``return <value>`` in its own body — has a ``Returns`` section
  (a generator: ``Yields`` or ``Returns``).  Properties are exempt: their one-line docstring
  says what they are.
* **Units.**  A parameter named like a physical quantity of the thesis (the names in
  :data:`PHYSICAL`, each with the quantity it denotes) states its unit: its entry contains a
  bracketed unit, i.e. a ``[...]`` group holding one of the unit symbols of SPEC §1
  (``d``, ``t0``, ``m``, ``k_N``, ``G*``, ``rad``; ``s``, ``MiB``, ``px`` for costs) or the
  word ``units``/``unit``/``dimensionless``, or says ``dimensionless`` (an interval such as
  ``[0, 1]`` is not a unit).  Parameters annotated or defaulted as
  ``bool``, ``int`` or ``str`` are flags, counts or names, not quantities, and are exempt
  (``increment`` is a strain step in one function and a boolean switch in another); so is an
  entry whose documented type names no numeric type (``v : object`` of a formatter, a
  ``Packing``): the rule is for numbers and arrays of numbers.

:data:`EXEMPT` lists the callables exempt from every check and :data:`DOCSTRING_ONLY` those
that need a docstring but no sections (``fnmatch`` patterns on ``module:qualname``), each with
its reason.  The test reports every offender in one failure message
(``module:qualname: what is missing``).
"""
from __future__ import annotations

import ast
import fnmatch
import importlib
import inspect
import pkgutil
import re
import textwrap

import thesis_repro

#: Parameter names that denote a physical quantity, with the quantity; their entry must state
#: a unit.  Matched against the whole name (``re.fullmatch``).
PHYSICAL = {
    r"phi|phis|phi_\w+": "area fraction",
    r"d?gammas?|d?gamma_\w+|gdot|dgammas": "strain, strain increment or strain rate",
    r"dts?|dt\w+|\w+_dts?": "time step",
    r"k[nt]s?|k_[nNtT]|kt_over_kn": "contact stiffness",
    r"q|qref|qdot|dq|v|v_scale": "generalized coordinates, displacements, velocities",
    r"omegas?|omega_\w+|d_omega": "eigenfrequency",
    r"\w*tol|tols|tol_\w+": "tolerance (force, residual or relative)",
    r"f_th|fth|f_ths": "force threshold F_Th",
    r"L|offset|voffset|doffset|skin|diam|rx|ry|xn_floor|overlap": "length, image offset",
    r"mass|gmass|stiffness": "mass, stiffness",
    r"t|t_\w+": "time",
    r"lam|lams": "eigenvalue of J or H",
    r"sigma|sigma_\w+|g_drop|g_prev|g|rigidity": "stress or rigidity",
    r"eta|mu|force|angle|h": "damping, friction coefficient, force, angle, finite-difference step",
}
_PHYS = re.compile("|".join(f"(?:{k})" for k in PHYSICAL))

#: Unit symbols accepted inside brackets (SPEC §1), or words saying the quantity's unit.
_UNIT_IN_BRACKETS = re.compile(
    r"\[[^\[\]]*(?<![\w.])(?:d|t0|t_0|m|k_N|G\*|rad|s|MiB|px|units?|dimensionless)(?![\w(])"
    r"[^\[\]]*\]")

#: Public callables exempt from the check, each with the reason.
EXEMPT: dict[str, str] = {}

#: Callables that need a docstring but no Parameters/Returns sections, each with the reason.
DOCSTRING_ONLY: dict[str, str] = {
    "cli:cmd_*": "a verb's handler: its one argument is the parsed argparse.Namespace of the "
                 "verb (the options are documented by --help) and it returns the exit code "
                 "listed in the module docstring",
}

_SECTION_UNDERLINE = re.compile(r"^\s*-{3,}\s*$")


def _modules():
    yield thesis_repro
    for info in pkgutil.walk_packages(thesis_repro.__path__, thesis_repro.__name__ + "."):
        yield importlib.import_module(info.name)


def _sections(doc: str) -> dict[str, list[str]]:
    """Split a cleaned numpy-style docstring into {section title: its lines}."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {}
    current = None
    i = 0
    while i < len(lines):
        if i + 1 < len(lines) and _SECTION_UNDERLINE.match(lines[i + 1]) and lines[i].strip():
            current = lines[i].strip()
            out.setdefault(current, [])
            i += 2
            continue
        if current is not None:
            out[current].append(lines[i])
        i += 1
    return out


#: numpy's order of the sections this test reads (numpydoc's "Sections"), by rank.
_ORDER = {"Parameters": 0, "Attributes": 0, "Other Parameters": 1, "Returns": 2, "Yields": 2,
          "Receives": 3, "Raises": 4, "Warns": 5, "Warnings": 6, "See Also": 7, "Notes": 8,
          "References": 9, "Examples": 10}


def _check_order(where: str, doc: str, problems: list[str]) -> None:
    ranks = [(_ORDER[t], t) for t in _sections(doc) if t in _ORDER]
    for (r0, t0), (r1, t1) in zip(ranks, ranks[1:]):
        if r1 < r0:
            problems.append(f"{where}: section {t1!r} after {t0!r} (numpy order: Parameters, "
                            "Returns/Yields, Raises, Warns, See Also, Notes, References, "
                            "Examples)")
            return


def _entries(lines: list[str]) -> dict[str, str]:
    """{name: header line and description} of a Parameters-like section."""
    body = [ln for ln in lines if ln.strip()]
    if not body:
        return {}
    base = min(len(ln) - len(ln.lstrip()) for ln in body)
    out: dict[str, str] = {}
    names: list[str] = []
    for ln in lines:
        indent = len(ln) - len(ln.lstrip())
        if ln.strip() and indent == base:
            head = ln.strip()
            names = [n.strip().lstrip("*") for n in head.split(" : ")[0].split(",")]
            names = [n for n in names if n]
            for n in names:
                out[n] = head
        elif names:
            for n in names:
                out[n] += "\n" + ln
    return out


#: Words of a documented type that make the entry a number or an array of numbers.
_NUMERIC_TYPE = re.compile(r"float|array|sparse|matrix|complex|number|real|scalar|sequence|"
                           r"list|tuple|\(")


def _numeric_entry(text: str) -> bool:
    head = text.splitlines()[0]
    if " : " not in head:
        return True                     # no type given: the description must say the unit
    return bool(_NUMERIC_TYPE.search(head.split(" : ", 1)[1]))


def _has_unit(text: str) -> bool:
    return bool(_UNIT_IN_BRACKETS.search(text)) or "dimensionless" in text


def _flag_like(par: inspect.Parameter) -> bool:
    ann = par.annotation
    if isinstance(ann, str):
        if ann.split("|")[0].strip() in ("bool", "int", "str"):
            return True
    elif ann in (bool, int, str):
        return True
    return isinstance(par.default, (bool, str)) or (
        type(par.default) is int and ann is inspect.Parameter.empty)


def _returns_value(func) -> tuple[bool, bool]:
    """(returns a value, is a generator) from the function's own body."""
    try:
        src = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return False, False
    tree = ast.parse(src)
    fdef = next((n for n in ast.walk(tree)
                 if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))), None)
    if fdef is None:
        return False, False
    ret = gen = False
    stack = list(fdef.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            ret = True
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            gen = True
        stack.extend(ast.iter_child_nodes(node))
    return ret, gen


def _check_params(where: str, params, doc: str, problems: list[str],
                  sections=("Parameters", "Other Parameters"), strict: bool = True) -> None:
    secs = _sections(doc)
    entries: dict[str, str] = {}
    for s in sections:
        entries.update(_entries(secs.get(s, [])))
    if params and not any(s in secs for s in sections):
        problems.append(f"{where}: no {' or '.join(sections[:2])} section "
                        f"(parameters: {', '.join(p.name for p in params)})")
        return
    missing = [p.name for p in params if p.name not in entries]
    if missing:
        problems.append(f"{where}: parameters not documented: {', '.join(missing)}")
    if strict:
        names = {p.name for p in params}
        unknown = [n for n in entries if n not in names]
        if unknown and not any(p.kind is p.VAR_KEYWORD for p in params):
            problems.append(f"{where}: documented parameters not in the signature: "
                            f"{', '.join(unknown)}")
    for p in params:
        if p.name in entries and _PHYS.fullmatch(p.name) and not _flag_like(p) \
                and _numeric_entry(entries[p.name]) and not _has_unit(entries[p.name]):
            problems.append(f"{where}: parameter {p.name!r} has no unit in brackets "
                            "(or 'dimensionless')")


def _signature_params(func, drop_first: bool):
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return None, []
    params = list(sig.parameters.values())
    if drop_first and params:
        params = params[1:]
    return sig, params


def _matches(where: str, pat: str) -> bool:
    """``module:qualname`` matches ``pat`` with or without its subpackage (``app.cli`` = ``cli``)."""
    mod, _, qual = where.partition(":")
    return fnmatch.fnmatchcase(where, pat) or fnmatch.fnmatchcase(
        f"{mod.rpartition('.')[2]}:{qual}", pat)


def _exempt(where: str) -> bool:
    return any(_matches(where, pat) for pat in EXEMPT)


def _docstring_only(where: str) -> bool:
    return any(_matches(where, pat) for pat in DOCSTRING_ONLY)


def _check_function(where: str, func, problems: list[str], *, drop_first: bool = False) -> None:
    func = inspect.unwrap(getattr(func, "py_func", func))
    doc = func.__doc__
    if not doc or not doc.strip():
        problems.append(f"{where}: no docstring")
        return
    if _docstring_only(where):
        return
    _check_order(where, doc, problems)
    sig, params = _signature_params(func, drop_first)
    if sig is None:
        return
    _check_params(where, params, doc, problems)
    ann = sig.return_annotation
    annotated = ann is not inspect.Signature.empty
    ret, gen = _returns_value(func)
    wants = (ann not in (None, "None", "NoReturn")) if annotated else (ret or gen)
    if wants:
        secs = _sections(doc)
        ok = ("Yields" in secs or "Returns" in secs) if gen else "Returns" in secs
        if not ok:
            problems.append(f"{where}: no {'Yields' if gen else 'Returns'} section")


def _constructor_params(cls):
    own = cls.__dict__
    if "__init__" in own:
        init = own["__init__"]
    elif "__new__" in own:
        init = own["__new__"]
        init = getattr(init, "__func__", init)
    else:
        return None
    try:
        params = list(inspect.signature(init).parameters.values())[1:]
    except (TypeError, ValueError):
        return None
    return [p for p in params if not p.name.startswith("_")]


def _check_class(where: str, cls, problems: list[str]) -> None:
    doc = cls.__doc__
    # a dataclass or NamedTuple without a docstring gets a generated signature string
    if not doc or not doc.strip() or doc.startswith(cls.__name__ + "("):
        problems.append(f"{where}: no docstring")
    else:
        _check_order(where, doc, problems)
        params = _constructor_params(cls)
        if params:
            init = cls.__dict__.get("__init__")
            init_doc = getattr(init, "__doc__", None) or ""
            combined = doc + "\n" + init_doc if init_doc and "Parameters" in init_doc else doc
            sections = ("Parameters", "Attributes", "Other Parameters")
            secs = _sections(doc)
            if init_doc and "Parameters" in _sections(init_doc):
                _check_params(where, params, init_doc, problems)
            elif any(s in secs for s in sections):
                _check_params(where, params, combined, problems, sections, strict=False)
            else:
                _check_params(where, params, doc, problems, sections, strict=False)
    for name, member in cls.__dict__.items():
        if name.startswith("_"):
            continue
        sub = f"{where}.{name}"
        if _exempt(sub):
            continue
        if isinstance(member, property):
            if not (member.fget and member.fget.__doc__ and member.fget.__doc__.strip()):
                problems.append(f"{sub}: no docstring")
        elif isinstance(member, staticmethod):
            _check_function(sub, member.__func__, problems)
        elif isinstance(member, classmethod):
            _check_function(sub, member.__func__, problems, drop_first=True)
        elif inspect.isfunction(member):
            _check_function(sub, member, problems, drop_first=True)
        elif inspect.isclass(member) and member.__qualname__.startswith(cls.__qualname__ + "."):
            _check_class(sub, member, problems)


def _public(module):
    for name, obj in vars(module).items():
        if name.startswith("_"):
            continue
        if getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj) or hasattr(obj, "py_func") \
                or inspect.isfunction(inspect.unwrap(obj) if callable(obj) else None):
            yield name, obj


def collect() -> tuple[list[str], int]:
    """(every offender, number of public callables checked)."""
    problems: list[str] = []
    seen = 0
    for module in _modules():
        short = module.__name__.removeprefix("thesis_repro.")
        for name, obj in _public(module):
            where = f"{short}:{name}"
            if _exempt(where):
                continue
            if inspect.isclass(obj):
                n_methods = sum(1 for k, v in obj.__dict__.items() if not k.startswith("_") and (
                    isinstance(v, (property, staticmethod, classmethod)) or inspect.isfunction(v)))
                seen += 1 + n_methods
                _check_class(where, obj, problems)
            else:
                seen += 1
                _check_function(where, obj, problems)
    return problems, seen


def test_exempt_entries_exist():
    """Every exemption names a callable that exists (the list may only shrink)."""
    names = set()
    for module in _modules():
        short = module.__name__.removeprefix("thesis_repro.")
        for name, obj in _public(module):
            names.add(f"{short}:{name}")
            if inspect.isclass(obj):
                names.update(f"{short}:{name}.{k}" for k in obj.__dict__)
    stale = sorted(pat for pat in (*EXEMPT, *DOCSTRING_ONLY)
                   if not any(_matches(n, pat) for n in names))
    assert not stale, f"exemptions for callables that no longer exist: {stale}"


def test_public_docstrings():
    problems, seen = collect()
    assert seen > 0
    assert not problems, (f"{len(problems)} docstring problems in {seen} public callables:\n"
                          + "\n".join(sorted(problems)))
