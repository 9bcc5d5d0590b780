"""The app's tests need a display (Xvfb is enough: `xvfb-run -a .venv/bin/python -m pytest`)."""

import os
import sys
from pathlib import Path

import pytest

APP_TESTS = Path(__file__).parent
QT_FIXTURES = {"qapp", "qtbot", "window", "display"}


def _display_problem() -> str | None:
    if os.environ.get("QT_QPA_PLATFORM", "").startswith("offscreen"):
        return "QT_QPA_PLATFORM=offscreen renders the 3D views black; run under xvfb-run -a instead"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display for the Qt window: run the tests under xvfb-run -a"
    return None


def pytest_collection_modifyitems(config, items):
    problem = _display_problem()
    if problem is None:
        return
    skip = pytest.mark.skip(reason=problem)
    for item in items:
        if APP_TESTS in Path(str(item.fspath)).parents and QT_FIXTURES & set(item.fixturenames):
            item.add_marker(skip)


@pytest.fixture()
def display():
    """For tests that start the app in a subprocess: they need a display too (skipped without one)."""
