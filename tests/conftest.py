"""Fixtures shared across the test modules, and the markers that follow from them.

    shipped_bundle   the committed bundle/ (the test fails, naming the path, where it is missing)
    shipped_engine   one Engine on it for the session (tests that change an engine make their own)
    live_server      `with live_server(**settings) as server`: the app under uvicorn on loopback

A test that takes `live_server` is marked `server`; one that takes test_packaging's `serving` (a fresh
install from the package index) is marked `index`. `pytest -m "not index and not server"` is the quick
run; the default runs everything, as CI does.
"""

import sys
from pathlib import Path

import pytest
from servers import Server

from export.bundle import MANIFEST
from service.engine import Engine
from service.settings import DEFAULT_BUNDLE

MARKING_FIXTURES = {"live_server": "server", "serving": "index"}
# tools/ is run from a checkout, not installed: the tests that measure with it import it from here.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pytest_collection_modifyitems(items):
    for item in items:
        for fixture, marker in MARKING_FIXTURES.items():
            if fixture in getattr(item, "fixturenames", ()):
                item.add_marker(marker)


@pytest.fixture(scope="session")
def shipped_bundle():
    assert (DEFAULT_BUNDLE / MANIFEST).is_file(), f"the shipped bundle is missing from {DEFAULT_BUNDLE}"
    return DEFAULT_BUNDLE


@pytest.fixture(scope="session")
def shipped_engine(shipped_bundle):
    return Engine(shipped_bundle)


@pytest.fixture
def live_server():
    return Server
