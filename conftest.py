"""Shared pytest options: the scale of validation runs.

``pytest --scale paper`` runs the thesis's sizes (hours); the default ``quick`` is what CI runs.
"""
import os

import pytest


def pytest_addoption(parser):
    parser.addoption("--scale", action="store", default=os.environ.get("THESIS_REPRO_SCALE", "quick"),
                     choices=("quick", "paper"), help="quick (CI, minutes) or paper (thesis sizes)")


@pytest.fixture(scope="session")
def scale(request):
    """'quick' or 'paper' (from --scale or THESIS_REPRO_SCALE)."""
    return request.config.getoption("--scale")


def pytest_configure(config):
    """One results cache and one figure folder per test session (unless the caller set them),
    so the chapters executed as notebooks and the validation tests share prepared packings
    instead of recomputing them, and nothing is written into the working tree."""
    import tempfile

    base = None
    for var, sub in (("THESIS_REPRO_RESULTS", "results"), ("THESIS_REPRO_FIGURES", "figures")):
        if not os.environ.get(var):
            if base is None:
                base = tempfile.mkdtemp(prefix="thesis_repro_pytest_")
            os.environ[var] = os.path.join(base, sub)
