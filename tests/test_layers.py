"""The package's layers, checked mechanically on its import statements.

Every module of ``thesis_repro`` belongs to one layer; a module may import only from its own
layer or a lower one (function-level imports count too):

    kernel (0) < analysis (1) < protocols (2) < studies (3) < app (4)

``store`` sits beside the stack: it may import only the kernel, and the studies and the app use
it.  A new module must be placed in :data:`LAYERS` (the test fails otherwise), so the layering is
decided when the module is written, not discovered later.
"""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "thesis_repro"

ORDER = {"kernel": 0, "analysis": 1, "protocols": 2, "studies": 3, "app": 4}

LAYERS = {
    # state and dynamics: model, packing, the minimum image, neighbours, forces, integrators
    "model": "kernel", "geometry": "kernel", "forces": "kernel", "neighbors": "kernel",
    "packing": "kernel", "integrate": "kernel", "guards": "kernel",
    # atomic file writes (every writer of the package, checkpoints of the protocols included)
    "atomic": "kernel",
    # what is measured on one force-balanced state
    "contacts": "analysis", "matrices": "analysis", "modes": "analysis", "rattlers": "analysis",
    "rigidity": "analysis", "printed": "analysis", "fd": "analysis", "_threads": "analysis",
    # what is done to a packing
    "protocols": "protocols", "relaxers": "protocols", "aqs": "protocols", "shear": "protocols",
    # the computations behind each chapter and their parameters per scale
    "ch3": "studies", "ch4_runs": "studies", "ch4_linear": "studies", "precursor": "studies",
    "atlas": "studies", "scales": "studies", "estimators": "studies",
    "appendix_studies": "studies",
    "verlet_accuracy": "studies", "verlet_reference": "studies", "verlet_errors": "studies",
    "verlet_orders": "studies",
    # files: records, cached values, the sweep engine, foreign packing formats
    "store": "store", "cached": "store", "sweep": "store", "interchange": "store",
    # the run settings: the one module that reads the environment
    "settings": "store",
    # the command, runner, report, book, figures, benchmarks summary, analysis of a foreign file
    "cli": "app", "runner": "app", "report": "app", "book": "app", "figures": "app",
    "bench": "app", "paper": "app", "analysis": "app", "__init__": "app",
}

#: Imports that break the rule today, each with the reason; the list may only shrink.
KNOWN: dict = {}


def modules():
    return sorted(p.stem for p in PKG.glob("*.py"))


def imports(name: str) -> set[str]:
    """Package modules imported by ``name`` (module- and function-level)."""
    tree = ast.parse((PKG / f"{name}.py").read_text())
    own = set(modules())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                out |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
            elif node.module and node.module.split(".")[0] == "thesis_repro":
                parts = node.module.split(".")
                out |= {parts[1]} if len(parts) > 1 else {a.name for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names
                    if a.name.startswith("thesis_repro.")}
    return (out & own) - {name}


def allowed(src: str, dst: str) -> bool:
    a, b = LAYERS[src], LAYERS[dst]
    if b == "store":                   # records: for the store itself, the studies and the app
        return a in ("store", "studies", "app")
    if a == "store":                   # the store builds on the kernel only
        return b == "kernel"
    return ORDER[b] <= ORDER[a]


def test_every_module_has_a_layer():
    missing = [m for m in modules() if m not in LAYERS]
    assert not missing, f"place these modules in tests/test_layers.py LAYERS: {missing}"
    stale = [m for m in LAYERS if m not in modules()]
    assert not stale, f"LAYERS names modules that no longer exist: {stale}"


@pytest.mark.parametrize("name", modules())
def test_imports_point_down(name):
    if name not in LAYERS:
        pytest.fail(f"{name} has no layer (see test_every_module_has_a_layer)")
    bad = sorted(d for d in imports(name)
                 if not allowed(name, d) and (name, d) not in KNOWN)
    assert not bad, (f"{name} ({LAYERS[name]}) imports {bad} "
                     f"({', '.join(LAYERS[b] for b in bad)}): imports must point down")


def test_known_exceptions_still_exist():
    """An exception that no longer occurs is removed from KNOWN, so the list only shrinks."""
    gone = [k for k in KNOWN if k[1] not in imports(k[0])]
    assert not gone, f"remove from KNOWN (no longer imported): {gone}"
