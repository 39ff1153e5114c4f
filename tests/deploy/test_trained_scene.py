"""The live loop's plant and the export metadata follow the checkpoint's run configuration."""

from __future__ import annotations

import mujoco
import pytest
import torch
from tests.run_checkpoint import run_cfg, write_checkpoint

from bwm.cli import export as export_cli
from bwm.cli.play import LiveOptions, _setup
from bwm.deploy.plant import SimPlant
from bwm.errors import BwmInputError
from bwm.sim.scene import SceneCfg


def _floor_friction(plant: SimPlant) -> float:
    m = plant.sim.models[0]
    return float(m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor"), 0])


def _seconds_per_step(plant: SimPlant) -> float:
    plant.set_pose(plant.stand_qpos())
    before = plant.sim.datas[0].time
    plant.step(plant.pd_targets(torch.zeros(1, 29)))
    return plant.sim.datas[0].time - before


def test_plant_has_the_trained_friction_and_control_period(tmp_path):
    path = write_checkpoint(tmp_path / "c.pt", run_cfg(SceneCfg(decimation=2, floor_friction=0.8)))
    plant = SimPlant.trained(path)
    assert _floor_friction(plant) == pytest.approx(0.8)
    assert plant.control_dt_s == pytest.approx(0.01)
    assert _seconds_per_step(plant) == pytest.approx(0.01)  # 2 physics steps of 5 ms
    plant.close()
    default = SimPlant.trained(write_checkpoint(tmp_path / "d.pt", run_cfg()))
    assert _floor_friction(default) == pytest.approx(1.0)
    assert _seconds_per_step(default) == pytest.approx(0.02)
    default.close()
    with pytest.raises(BwmInputError, match="drives 'g1', not 'h1'"):
        SimPlant.trained(path, robot="h1")


def test_play_builds_the_trained_plant_and_refuses_another_control_rate(tmp_path):
    slippery = write_checkpoint(tmp_path / "s.pt", run_cfg(SceneCfg(floor_friction=0.8)))
    _, plant = _setup(slippery, LiveOptions())
    assert _floor_friction(plant) == pytest.approx(0.8)
    plant.close()
    fast = write_checkpoint(tmp_path / "f.pt", run_cfg(SceneCfg(decimation=2)))
    with pytest.raises(BwmInputError, match="steps at 100 Hz, the live loop at 50 Hz"):
        _setup(fast, LiveOptions())


def test_export_metadata_has_the_trained_rate_and_window(tmp_path, monkeypatch):
    written = {}

    def fake_export(model, path, meta, filter_cfg):  # the metadata only, not the graph
        written.update(meta)
        path.write_bytes(b"")
        return path

    monkeypatch.setattr(export_cli, "export_onnx", fake_export)
    cfg = run_cfg(SceneCfg(decimation=2), window_frames=9)
    export_cli.export(write_checkpoint(tmp_path / "c.pt", cfg), onnx=tmp_path / "x.onnx")
    window = written["observation_layout"]["window"]
    assert written["control_hz"] == pytest.approx(100.0) and written["robot"] == "g1"
    assert window["frames"] == 9 and window["frame_dt_s"] == pytest.approx(0.01)
