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
