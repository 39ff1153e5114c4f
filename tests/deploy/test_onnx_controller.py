"""The ONNX Runtime step against the torch controller, in the live loop and through `bwm play`."""

from __future__ import annotations

import dataclasses
import io
import sys

import numpy as np
import pytest
import torch
from tests.deploy.conftest import SMALL
from tests.deploy.test_live_sources import frame_msg

from bwm.controller import Controller, InvalidateReason
from bwm.deploy.loop import LiveLoop, LoopCfg, LoopMode, Pacing
from bwm.deploy.sources import WebSocketSource
from bwm.model import BehaviorWorldModel

pytest.importorskip("onnxruntime")

TOL = 1e-5
"""Largest action difference allowed (the actions are O(1); float32 reassociation is ~1e-7)."""


@pytest.fixture(scope="module")
def exported(small_model, tmp_path_factory):
    """The small model's step exported once (the export takes tens of seconds)."""
    from bwm.deploy.export import deployment_metadata, export_onnx
    from bwm.filter import FilterCfg
    from bwm.robots import get_robot

    meta = deployment_metadata(get_robot("g1"), small_model.cfg, FilterCfg(), 50.0, 10)
    return export_onnx(small_model, tmp_path_factory.mktemp("onnx") / "step.onnx", meta)


class Twin:
    """Both controllers behind the loop's interface: torch drives, ONNX is fed the same."""

    compiled = True  # no stage hooks

    def __init__(self, torch_ctrl, onnx_ctrl) -> None:
        self.a, self.b = torch_ctrl, onnx_ctrl
        self.steps: list[tuple] = []

    @property
    def r_safe(self):
        return self.a.r_safe

    @r_safe.setter
    def r_safe(self, value) -> None:
        self.a.r_safe = self.b.r_safe = value

    def invalidate(self, mask, reason) -> None:
        self.a.invalidate(mask, reason)
        self.b.invalidate(mask, reason)

    def reset(self, mask) -> None:
        self.a.reset(mask)
        self.b.reset(mask)

    def step(self, window, state, *, a_prev=None):
        ours, theirs = (
            self.a.step(window, state, a_prev=a_prev),
            self.b.step(window, state, a_prev=a_prev),
        )
        self.steps.append((ours, theirs, a_prev is not None))
        return ours


def test_onnx_steps_equal_the_torch_controller_in_a_live_rollout(small_model, plant, exported):
    from bwm.deploy.onnx_controller import OnnxController

    onnx = OnnxController(exported, float("inf"))
    onnx.warm_up()  # must leave the fresh state as it was
    assert not onnx.has_mixture.any() and not onnx.cache.valid.any()
    twin = Twin(Controller(small_model, float("inf")), onnx)
    src = WebSocketSource(plant.robot.num_joints, port=0)
    plant.set_pose(plant.stand_qpos())
    loop = LiveLoop(twin, src, plant, LoopCfg(pacing=Pacing.FREE_RUN, warmup_steps=0))
    seq = iter(range(10**6))
    try:
        for _ in range(11):
            src.receive(frame_msg(next(seq), joint_pos=[0.05] * 29))
        for t in range(48):
            src.receive(frame_msg(next(seq), joint_pos=[0.05 + 0.01 * t] * 29))
            if t == 12:
                loop.request_r_safe(3.0)  # fires on this untrained network
            if t == 20:
                src.receive('{"type": "switch"}')
            if t == 30:
                twin.reset(torch.ones(1, dtype=torch.bool))
            if t == 38:
                loop.request_r_safe(float("inf"))  # the filter off
            loop.step()
            assert loop.mode is LoopMode.RUNNING
    finally:
        loop.close()
    assert len(twin.steps) == 48 and loop.switches == 1
    gap = max(float((a.action - b.action).abs().max()) for a, b, _ in twin.steps)
    assert gap < TOL
    for name in ("fired", "passed_through"):
        got = [bool(getattr(b, name)[0]) for _, b, _ in twin.steps]
        assert got == [bool(getattr(a, name)[0]) for a, _, _ in twin.steps], name
    for a, b, _ in twin.steps:
        np.testing.assert_allclose(b.m2.numpy(), a.m2.numpy(), rtol=1e-4, atol=1e-4)
    passed = [i for i, (a, _, _) in enumerate(twin.steps) if a.passed_through[0]]
    assert passed == [0, 20, 30]  # the first step, the steps after the switch and the reset
    fired = [bool(a.fired[0]) for a, _, _ in twin.steps]
    assert any(fired[12:38]) and not any(fired[:12]) and not any(fired[38:])
    assert loop.log.r_safe[11] == np.inf and loop.log.r_safe[12] == 3.0
    state = twin.a.state()
    torch.testing.assert_close(onnx.cache.valid, state.cache.valid, rtol=0, atol=0)
    torch.testing.assert_close(onnx.mixture.mu, state.mixture.mu, rtol=1e-4, atol=1e-5)


def test_onnx_controller_resets_and_resumes_per_env(small_model, exported):
    from bwm.deploy.onnx_controller import OnnxController

    b, gen = 3, torch.Generator().manual_seed(2)
    ref, onnx = Controller(small_model, 1.0, num_envs=b), OnnxController(exported, 1.0, b)
    onnx.r_safe = ref.r_safe = torch.tensor([1.0, 0.5, float("inf")])
    saved, worst = None, 0.0
    for t in range(24):
        window, state = torch.randn(b, 440, generator=gen), torch.randn(b, 67, generator=gen)
        if t in (5, 15):
            mask = torch.tensor([True, False, t == 15])
            ref.reset(mask)
            onnx.reset(mask)
        if t == 9:
            mask = torch.tensor([False, True, False])
            ref.invalidate(mask, InvalidateReason.PD_HANDOFF)
            onnx.invalidate(mask, InvalidateReason.PD_HANDOFF)
        a_prev = torch.zeros(b, 29) if t == 16 else None  # explicit a_{t-1} just after a reset
        ours, theirs = (
            ref.step(window, state, a_prev=a_prev),
            onnx.step(window, state, a_prev=a_prev),
        )
        worst = max(worst, float((ours.action - theirs.action).abs().max()))
        assert theirs.passed_through.tolist() == ours.passed_through.tolist()
        assert theirs.fired.tolist() == ours.fired.tolist()
        if t == 10:
            saved = onnx.state()
    assert worst < TOL
    onnx.load_state(saved)  # an exact resume from a saved state
    torch.testing.assert_close(onnx.cache.t, saved.cache.t, rtol=0, atol=0)


def test_action_gap_tells_the_exported_model_from_another(small_model, exported):
    from bwm.deploy.onnx_controller import OnnxController

    onnx = OnnxController(exported)
    assert onnx.r_safe == 3.0  # the metadata's default
    assert onnx.action_gap(small_model) < TOL
    torch.manual_seed(5)
    assert onnx.action_gap(BehaviorWorldModel(SMALL).eval()) > 1e-3  # other weights
    assert (
        onnx.action_gap(BehaviorWorldModel(dataclasses.replace(SMALL, num_layers=2)).eval())
        == np.inf
    )
    assert not onnx.has_mixture.any()  # the check left the fresh state as it was


def test_play_runs_the_onnx_runtime(standing_file, checkpoint_path, exported, capsys, monkeypatch):
    from bwm.cli.play import LiveOptions, play

    monkeypatch.setattr(sys, "stdin", io.StringIO("2.0\n"))
    live = LiveOptions(duration_s=0.5, runtime="onnx", onnx=exported)
    assert play(checkpoint_path, motion=standing_file, live=live) == 0
    out = capsys.readouterr().out
    assert "R_safe -> 2 from the next step" in out and "transformer" in out
    with pytest.raises(ValueError, match="needs --runtime onnx"):
        LiveOptions(onnx=exported)
    with pytest.raises(ValueError, match="--compile"):
        LiveOptions(runtime="onnx", compile=True)


def test_play_refuses_an_onnx_file_of_another_network(
    standing_file, tmp_path, exported, monkeypatch
):
    from bwm.checkpoint import save_checkpoint
    from bwm.cli.play import LiveOptions, play
    from bwm.errors import BwmInputError
    from bwm.train.config import TrainCfg
    from bwm.train.factory import build_policy

    torch.manual_seed(7)
    cfg = TrainCfg(policy="bwm", num_envs=4, model=SMALL)
    other = tmp_path / "other.pt"
    save_checkpoint(
        other, {"policy": build_policy(cfg, critic_dim=16).state_dict(), "train_cfg": cfg}
    )
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    live = LiveOptions(duration_s=0.2, runtime="onnx", onnx=exported)
    with pytest.raises(BwmInputError, match="does not compute the step"):
        play(other, motion=standing_file, live=live)


def test_play_exports_once_into_the_cache_and_replaces_a_stale_entry(
    standing_file, checkpoint_path, exported, tmp_path, capsys, monkeypatch
):
    import shutil

    import bwm.deploy.export as export
    from bwm.checkpoint import save_checkpoint
    from bwm.cli.play import LiveOptions, play
    from bwm.train.config import TrainCfg
    from bwm.train.factory import build_policy

    monkeypatch.setenv("BWM_CACHE", str(tmp_path / "cache"))
    writes = []

    def fake_export(model, path, metadata):  # the small model's graph, without the slow export
        writes.append(path)
        return shutil.copy(exported, path)

    monkeypatch.setattr(export, "export_onnx", fake_export)
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    live = LiveOptions(duration_s=0.2, runtime="onnx")
    assert play(checkpoint_path, motion=standing_file, live=live) == 0
    assert play(checkpoint_path, motion=standing_file, live=live) == 0
    assert len(writes) == 1 and writes[0].parent == tmp_path / "cache" / "onnx"
    assert capsys.readouterr().out.count("exporting the step to ONNX") == 1

    # Another network: its own entry; the fake writes a graph of other weights, so the entry is
    # found stale, written again, and still wrong: refused, not run.
    torch.manual_seed(7)
    cfg = TrainCfg(policy="bwm", num_envs=4, model=SMALL)
    other = tmp_path / "other.pt"
    save_checkpoint(
        other, {"policy": build_policy(cfg, critic_dim=16).state_dict(), "train_cfg": cfg}
    )
    with pytest.raises(RuntimeError, match="does not compute its step"):
        play(other, motion=standing_file, live=live)
    assert len(writes) == 3 and writes[1] == writes[2] != writes[0]


def test_the_export_cache_keys_the_name_pretrained_by_the_shipped_file(tmp_path, monkeypatch):
    import hashlib

    import bwm.deploy.export as export
    from bwm.checkpoint import resolve_checkpoint

    monkeypatch.setenv("BWM_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)  # no file called `pretrained` here: the name must be resolved
    written = []
    monkeypatch.setattr(export, "export_onnx", lambda model, path, meta: written.append(path))
    path = export.cached_export(None, "pretrained", {})
    shipped = hashlib.sha256(resolve_checkpoint("pretrained").read_bytes()).hexdigest()[:24]
    assert written == [path] and path.name.startswith(shipped)
