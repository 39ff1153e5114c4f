"""The run configuration read back as plain data: known settings, defaults, bad input."""

from __future__ import annotations

import dataclasses

import pytest
from tests.run_checkpoint import run_cfg, write_checkpoint

from bwm.errors import BwmInputError
from bwm.run_config import TrainedSetup, setup_from_plain, trained_setup
from bwm.sim.scene import SceneCfg


def test_stored_scene_and_window_come_back(tmp_path):
    scene = SceneCfg(decimation=2, floor_friction=0.8, num_box_slots=8)
    path = write_checkpoint(tmp_path / "c.pt", run_cfg(scene, window_frames=9))
    setup = trained_setup(path)
    assert setup.scene == scene and setup.robot == "g1" and setup.window_frames == 9
    assert setup.control_hz == pytest.approx(100.0)  # 1 / (2 x 0.005 s)
    assert setup.env["observations"]["window_frames"] == 9


def test_a_config_without_env_gets_the_defaults():
    """Checkpoints from before the run configuration held the env (the shipped one)."""
    assert setup_from_plain({}) == TrainedSetup()
    assert setup_from_plain({"model": {"window_dim": 440}}).control_hz == pytest.approx(50.0)


def test_a_scene_this_code_does_not_know_is_refused(tmp_path):
    plain = dataclasses.asdict(run_cfg())
    plain["env"]["scene"]["warp_drive"] = 1
    with pytest.raises(ValueError, match="no fields"):
        setup_from_plain(plain)
    with pytest.raises(ValueError, match="whole number of frames"):
        setup_from_plain({"model": {"window_dim": 441}})
    with pytest.raises(BwmInputError, match="no such checkpoint"):
        trained_setup(tmp_path / "missing.pt")
