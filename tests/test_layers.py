"""The package's layers, checked mechanically on its import statements.

Every module of ``thesis_repro`` lives in one subpackage, and the subpackage is its layer; a
module may import only from its own layer or a lower one (function-level imports count too):

    kernel (0) < analysis (1) < protocols (2) < studies (3) < app (4)

``store`` sits beside the stack: it may import only the kernel, and the studies and the app use
it.  The package's ``__init__`` is the public face and may import from every layer.  A module
placed directly in ``thesis_repro/`` (outside a layer) fails the test, so the layering is decided
when a module is written, not discovered later.
"""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "thesis_repro"

ORDER = {"kernel": 0, "analysis": 1, "protocols": 2, "studies": 3, "app": 4}
LAYERS = tuple(ORDER) + ("store",)

#: Imports that break the rule, each with the reason; the list may only shrink.
KNOWN: dict[tuple[str, str], str] = {}


def modules() -> list[str]:
    """Dotted names below ``thesis_repro`` ('kernel.forces', ...), package ``__init__``s too."""
    out = []
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG).with_suffix("")
        out.append(".".join(rel.parts))
    return out


def layer(mod: str) -> str:
    head = mod.split(".")[0]
    if mod == "__init__":
        return "public"
    return head if head in LAYERS else "unplaced"


def imports(mod: str) -> set[str]:
    """Package modules (dotted, below ``thesis_repro``) imported by ``mod``."""
    path = PKG.joinpath(*mod.split(".")).with_suffix(".py")
    tree = ast.parse(path.read_text())
    own = set(modules())
    here = mod.split(".")[:-1]
    out = set()

    def add(name):
        parts = name.split(".")
        for k in range(len(parts), 0, -1):   # longest prefix that is a module or a package
            cand = ".".join(parts[:k])
            if cand in own:
                out.add(cand)
                return
            if cand + ".__init__" in own:
                out.add(cand + ".__init__")
                return

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.split(".")[0] == "thesis_repro":
                name = node.module.partition(".")[2]
            else:
                continue
            for a in node.names:
                add(f"{name}.{a.name}" if name else a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("thesis_repro."):
                    add(a.name.partition(".")[2])
    return out - {mod}


def allowed(src: str, dst: str) -> bool:
    a, b = layer(src), layer(dst)
    if a == "public" or dst == "__init__":  # the public face; the top's version string
        return True
    if b == "store":                     # records: for the store itself, the studies and the app
        return a in ("store", "studies", "app")
    if a == "store":                     # the store builds on the kernel only
        return b == "kernel"
    return ORDER[b] <= ORDER[a]


def test_every_module_is_in_a_layer():
    loose = [m for m in modules() if layer(m) == "unplaced"]
    assert not loose, f"move these modules into one of {LAYERS}: {loose}"


@pytest.mark.parametrize("name", [m for m in modules() if layer(m) not in ("public",)])
def test_imports_point_down(name):
    bad = sorted(d for d in imports(name)
                 if not allowed(name, d) and (name, layer(d)) not in KNOWN)
    assert not bad, (f"{name} ({layer(name)}) imports {bad} "
                     f"({', '.join(layer(b) for b in bad)}): imports must point down")


def test_known_exceptions_still_exist():
    """An exception that no longer occurs is removed from KNOWN, so the list only shrinks."""
    gone = [k for k in KNOWN if not any(layer(d) == k[1] for d in imports(k[0]))]
    assert not gone, f"remove from KNOWN (no longer imported): {gone}"


def test_public_names_importable():
    """The names users and chapters rely on stay importable from the top of the package."""
    import thesis_repro as tr
    missing = [n for n in tr.__all__ if not hasattr(tr, n)]
    assert not missing, missing


def test_imports_are_absolute():
    """Inside the package every import names its layer (``from thesis_repro.kernel.forces
    import ...``): a relative import hides which layer it reaches into."""
    rel = []
    for mod in modules():
        path = PKG.joinpath(*mod.split(".")).with_suffix(".py")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                rel.append(f"{mod}:{node.lineno}")
    assert not rel, f"relative imports: {rel}"
