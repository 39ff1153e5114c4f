"""Fixtures for the simulator tests."""

from __future__ import annotations

import pytest

from bwm.sim.scene import SceneModel


@pytest.fixture(scope="session")
def scene(g1) -> SceneModel:
    return SceneModel.build(g1)
