"""The retargeter is causal, and every kind of bad human frame is rejected (the pose is held)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.conftest import standing_motion
from tests.retarget.human import as_human

from bwm.retarget.checks import REJECT_REASONS
from bwm.retarget.config import default_config
from bwm.retarget.ik import Retargeter
from bwm.retarget.skeleton import ALL_KEYPOINTS


@pytest.fixture(scope="module")
def capture(g1, rt_model):
    return as_human(rt_model, standing_motion(g1, num_frames=40))


def _run(g1, frames: np.ndarray) -> list:
    rt = Retargeter(g1, default_config(), human_height_m=1.32, fps=50.0)
    return [rt.step(f) for f in frames]


def test_output_at_t_ignores_later_frames(g1, capture):
    frames = capture.keypoints_w
    changed = frames.copy()
    t = 20
    changed[t + 1 :] += np.array([0.3, -0.2, 0.05])  # a different future
    changed[t + 1 :, :5] *= 1.1
    a, b = _run(g1, frames), _run(g1, changed)
    for i in range(t + 1):
        np.testing.assert_array_equal(a[i].qpos, b[i].qpos)
    assert not np.allclose(a[-1].qpos, b[-1].qpos)


def _bad(kind: str, frame: np.ndarray, prev: np.ndarray) -> np.ndarray:
    frame = frame.copy()
    k = ALL_KEYPOINTS.index
    if kind == "missing_joint":
        frame[k("left_wrist")] = np.nan
    elif kind == "non_finite":
        frame[k("right_knee"), 2] = np.inf
    elif kind == "teleport":
        frame += np.array([2.0, 0.0, 0.0])  # 2 m in 20 ms
    elif kind == "bone_length":
        frame[k("left_elbow")] = frame[k("left_shoulder")] + 2.0 * (
            frame[k("left_elbow")] - frame[k("left_shoulder")]
        )  # the upper arm doubles in length, at walking speed
    return frame


@pytest.mark.parametrize("kind", REJECT_REASONS)
def test_each_bad_frame_kind_is_rejected_and_the_pose_held(g1, capture, kind):
    frames = capture.keypoints_w
    rt = Retargeter(g1, default_config(), human_height_m=1.32, fps=50.0)
    for f in frames[:10]:
        assert rt.step(f).rejected is None
    held = rt.qpos
    step = rt.step(_bad(kind, frames[10], frames[9]))
    assert step.rejected == kind
    np.testing.assert_array_equal(step.qpos, held)
    # The stream goes on: the next good frame is accepted.
    assert rt.step(frames[11]).rejected is None


def test_a_stream_whose_limbs_changed_for_good_is_measured_anew(g1, capture):
    frames = capture.keypoints_w
    rt = Retargeter(g1, default_config(), human_height_m=1.32, fps=50.0)
    rt.step(frames[0])
    longer = frames[1].copy()
    k = ALL_KEYPOINTS.index
    longer[k("left_wrist")] += 0.6 * (frames[1, k("left_wrist")] - frames[1, k("left_elbow")])
    n = default_config().checks.rebase_after_frames
    reasons = [rt.step(longer, 0.02 * (i + 2)).rejected for i in range(n + 1)]
    assert reasons == ["bone_length"] * n + [None]
