"""Fixtures of the LAMMPS peer tests: small packings prepared once per session.

The tests here need the ``[peer]`` extra (``pip install -e '.[peer]'``); without an importable
LAMMPS they are skipped with the reason reported by :mod:`lammps_bridge`.
"""
import pytest

import thesis_repro as tr


def pytest_collection_modifyitems(items):
    from lammps_bridge import LAMMPS_AVAILABLE, LAMMPS_REASON
    for item in items:
        if "tests/peer/" in str(item.fspath).replace("\\", "/"):
            item.add_marker(pytest.mark.peer)
            if not LAMMPS_AVAILABLE:
                item.add_marker(pytest.mark.skip(reason=LAMMPS_REASON))


@pytest.fixture(scope="session")
def peer_base():
    """N = 64 harmonic packing: random start at phi = 0.6, compressed to phi = 0.88 in steps of
    1e-2 (FIRE to 1e-6 between increments, 1e-8 at the snapshot), friction switched on
    (xi_T = 0, theta = 0).  A realistic contact network, not a force-balanced thesis state."""
    model = tr.ContactModel("hooke")
    p = tr.random_start(64, model, seed=3)
    snap, _ = tr.compress(p, model, [0.88], increment=1e-2, tol=1e-8,
                          tol_intermediate=1e-6)[0.88]
    tr.switch_on_friction(snap)
    return snap
