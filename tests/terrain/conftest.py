"""Terrain test helpers: slow checks run only when asked for with `-m slow`."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config, items):
    # The project's addopts do not deselect `slow`; skip it here unless `-m` names it.
    if "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow check; run with `pytest -m slow`")
    for item in items:
        if "slow" in item.keywords and "tests/terrain" in str(item.fspath):
            item.add_marker(skip)
