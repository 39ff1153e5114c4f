"""Waiting without dropping the robot: the standing reference, the fall criterion, the loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bwm.deploy.loop import LiveLoop, LoopCfg, LoopMode, Pacing
from bwm.deploy.sources import Poll, SourceStats
from bwm.deploy.standing import StandingCfg, StandingReference, fallen

PRETRAINED = Path(__file__).parents[2] / "src/bwm/pretrained/g1_distilled_holosoma_wbt.pt"


class Silent:
    """A command source that never sends anything."""

    can_see_ahead = False

    def __init__(self) -> None:
        self.stats = SourceStats()

    def poll(self) -> Poll:
        return Poll()

    def close(self) -> None:
        pass


def _quat_about(axis: str, angle: float) -> np.ndarray:
    q = np.zeros(4)
    q[0] = math.cos(angle / 2)
    q["wxyz".index(axis)] = math.sin(angle / 2)
    return q


def test_reference_settles_from_the_start_pose_into_the_stand(g1):
    ref = StandingReference(g1, StandingCfg(settle_s=1.0), 0.02, 10)
    start_quat = np.array([0.9, 0.2, 0.1, 0.3])
    start_quat /= np.linalg.norm(start_quat)
    joints = g1.default_joint_pos_rad + 0.3
    ref.restart(np.array([1.0, 2.0, 0.5]), start_quat, joints)
    f0 = ref.frame(0.0)
    np.testing.assert_allclose(f0.root_pos_w, [1.0, 2.0, 0.5])
    np.testing.assert_allclose(f0.root_quat_w, start_quat)
    np.testing.assert_allclose(f0.joint_pos, joints)
    half = ref.frame(0.5)  # smoothstep(0.5) = 0.5
    np.testing.assert_allclose(half.joint_pos, g1.default_joint_pos_rad + 0.15)
    end = ref.frame(1.5)
    np.testing.assert_allclose(end.root_pos_w, [1.0, 2.0, g1.default_root_height_m])
    np.testing.assert_allclose(end.joint_pos, g1.default_joint_pos_rad)
    w, x, y, z = start_quat
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    np.testing.assert_allclose(end.root_quat_w, _quat_about("z", yaw), atol=1e-12)


def test_fall_criterion():
    cfg = StandingCfg(fall_height_m=0.45, fall_tilt_deg=60.0)
    q = np.zeros(7)
    q[2], q[3:7] = 0.78, [1.0, 0.0, 0.0, 0.0]
    assert not fallen(q, cfg)
    q[2] = 0.3
    assert fallen(q, cfg)
    q[2] = 0.78
    q[3:7] = _quat_about("x", math.radians(70))
    assert fallen(q, cfg)
    q[3:7] = _quat_about("y", math.radians(50))
    assert not fallen(q, cfg)


@pytest.mark.parametrize("wait", ["pd", "policy"])
def test_the_policy_steps_while_waiting_only_when_asked(plant, small_model, wait, one_thread):
    from bwm.controller import Controller

    plant.set_pose(plant.stand_qpos())
    controller = Controller(small_model)
    calls = []
    step = controller.step
    controller.step = lambda *a, **k: calls.append(1) or step(*a, **k)
    cfg = LoopCfg(pacing=Pacing.FREE_RUN, max_duration_s=0.2, wait=wait)
    loop = LiveLoop(controller, Silent(), plant, cfg)
    loop.run()
    assert set(loop.log.column("mode")) == {LoopMode.IDLE}
    assert len(calls) == (loop.log.count if wait == "policy" else 0)


@pytest.mark.parametrize("wait", ["pd", "policy"])
def test_waiting_on_the_policy_keeps_the_released_policy_standing(g1, wait, one_thread):
    from bwm.controller import Controller
    from bwm.deploy.checkpoint import load_bwm
    from bwm.deploy.plant import SimPlant

    plant = SimPlant.trained(PRETRAINED)
    qpos = plant.stand_qpos()
    qpos[plant.scene.joint_qpos_adr] += 0.1  # not quite the stand: the reference settles
    plant.set_pose(qpos)
    cfg = LoopCfg(pacing=Pacing.FREE_RUN, max_duration_s=3.0, wait=wait)
    loop = LiveLoop(Controller(load_bwm(PRETRAINED)), Silent(), plant, cfg)
    loop.run()
    down = fallen(plant.qpos, StandingCfg())
    plant.close()
    assert down == (wait == "pd")
    if wait == "policy":
        assert loop.falls == 0


class Pausing:
    """Frames of a clip one per poll, none for polls `pause` (a range), then frames again."""

    can_see_ahead = False

    def __init__(self, motion, pause: range) -> None:
        self.stats = SourceStats()
        self.motion, self.pause, self.polls, self.sent = motion, pause, 0, 0

    def poll(self) -> Poll:
        from bwm.deploy.messages import Frame

        self.polls += 1
        if self.polls in self.pause or self.sent >= self.motion.num_frames:
            return Poll()
        m, i = self.motion, self.sent
        self.sent += 1
        return Poll(frames=[Frame(m.root_pos_w[i], m.root_quat_w[i], m.joint_pos[i])])

    def close(self) -> None:
        pass


def test_a_paused_stream_is_held_by_the_policy_and_rejoined_by_a_switch(
    g1, plant, small_model, one_thread
):
    from tests.conftest import standing_motion

    from bwm.controller import Controller, InvalidateReason

    plant.set_pose(plant.stand_qpos())
    controller = Controller(small_model)
    calls, reasons = [], []
    step, invalidate = controller.step, controller.invalidate
    controller.step = lambda *a, **k: calls.append(1) or step(*a, **k)
    controller.invalidate = lambda m, r: reasons.append(r) or invalidate(m, r)
    source = Pausing(standing_motion(g1, num_frames=200), range(40, 70))
    cfg = LoopCfg(pacing=Pacing.FREE_RUN, max_duration_s=2.0, wait="policy")
    loop = LiveLoop(controller, source, plant, cfg)
    loop.run()
    modes = list(loop.log.column("mode"))
    changes = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert changes[:4] == [LoopMode.IDLE, LoopMode.RUNNING, LoopMode.HOLD, LoopMode.RUNNING]
    assert len(calls) == loop.log.count  # the policy drove every step, waiting or not
    assert reasons and set(reasons) == {InvalidateReason.BEHAVIOUR_SWITCH}
    assert loop.hold_events == 1
