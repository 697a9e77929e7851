"""Shared fixtures for the benchmarks: packings prepared once per session and cached on disk."""
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.kernel.packing import Packing
from thesis_repro.kernel.neighbors import Contacts

CACHE = Path(os.environ.get("THESIS_REPRO_BENCH_CACHE", Path(tempfile.gettempdir()) / "thesis_repro_bench"))


def jammed_packing(n: int, phi: float = 0.90, seed: int = 0, normal: str = "hertz") -> Packing:
    """A frictionless FB packing at ``phi`` prepared cheaply (increment 1e-2, intermediate
    tolerance 1e-8, snapshot to F_Th) and cached as npz; benchmarks need a realistic contact
    network, not a thesis-grade preparation."""
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"pack_{normal}_{n}_{phi:.4f}_{seed}.npz"
    if path.exists():
        z = np.load(path, allow_pickle=False)
        return Packing(z["q"], np.zeros_like(z["q"]), z["diam"], z["mass"], z["inertia"],
                       float(z["L"]), 0.0, Contacts())
    model = tr.ContactModel(normal)
    p = tr.random_start(n, model, seed=seed)
    snap, _ = tr.compress(p, model, [phi], increment=1e-2, tol=1e-12, tol_intermediate=1e-8)[phi]
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, q=snap.q, diam=snap.diam, mass=snap.mass, inertia=snap.inertia, L=snap.L)
    os.replace(tmp, path)
    return snap


@pytest.fixture(scope="session")
def packing_factory():
    return jammed_packing
