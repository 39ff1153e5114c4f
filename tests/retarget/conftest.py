"""Fixtures of the retargeting tests."""

from __future__ import annotations

import pytest

from bwm.retarget.ik import build_retarget_model
from bwm.robots.model import RobotModel


@pytest.fixture(scope="session")
def rt_model(g1) -> RobotModel:
    return build_retarget_model(g1)
