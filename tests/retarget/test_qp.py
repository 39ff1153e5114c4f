"""The retargeter's in-place QP gives mink.solve_ik's solution; batched link frames = looped."""

from __future__ import annotations

import mink
import numpy as np
import pytest
from tests.conftest import standing_motion
from tests.retarget.human import as_human

from bwm.retarget.config import default_config
from bwm.retarget.ik import Retargeter
from bwm.retarget.skeleton import ALL_KEYPOINTS
from bwm.retarget.targets import ORIENTED_LINKS, frame_from_x_z, frame_from_y_z, link_frames


@pytest.fixture(scope="module")
def capture(g1, rt_model):
    return as_human(rt_model, standing_motion(g1, num_frames=30))


def test_in_place_qp_solves_what_mink_solve_ik_solves(g1, capture, rng):
    rt = Retargeter(g1, default_config(), human_height_m=1.32, fps=50.0)
    for f in capture.keypoints_w[:5]:
        rt.step(f)
    q0, dt = rt.qpos, 0.02 / 3
    lo, hi = rt.model.jnt_range[1:].T
    adr = rt.rm.joint_qpos_adr
    at_bounds = 0
    for trial in range(12):
        q = q0.copy()
        if trial:  # joints spread over their ranges, some past a limit, and the root moved
            q[adr] = rng.uniform(lo - 0.05, hi + 0.05)
            q[:3] += rng.normal(scale=0.05, size=3)
        rt.conf.update(q)
        ours = rt.qp.solve(dt)
        try:
            theirs = mink.solve_ik(rt.conf, rt.tasks, dt, "daqp", damping=1e-4, limits=rt.limits)
        except mink.NoSolutionFound:
            assert ours is None
            continue
        assert ours is not None
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)
        upper, lower = rt.qp._upper[: rt.model.nv], rt.qp._lower[: rt.model.nv]
        at_bounds += int(np.sum(np.isclose(ours * dt, upper) | np.isclose(ours * dt, lower)))
    assert at_bounds > 0  # the bounds did bind somewhere


def _looped_frames(kp: np.ndarray) -> dict[str, np.ndarray]:
    """The link frames one by one, from the hints the `triads` docstring names."""
    p = {n: kp[..., i, :] for i, n in enumerate(ALL_KEYPOINTS)}
    hips = 0.5 * (p["left_hip"] + p["right_hip"])
    out = {
        "pelvis": frame_from_y_z(p["left_hip"] - p["right_hip"], p["pelvis"] - hips),
        "torso": frame_from_y_z(p["left_shoulder"] - p["right_shoulder"], p["neck"] - p["spine"]),
    }
    up = np.broadcast_to([0.0, 0.0, 1.0], (*kp.shape[:-2], 3))
    for s in ("left", "right"):
        out[f"{s}_foot"] = frame_from_x_z(p[f"{s}_toe"] - p[f"{s}_ankle"], up)
        knuckles = 0.5 * (p[f"{s}_index"] + p[f"{s}_pinky"])
        out[f"{s}_hand"] = frame_from_x_z(
            knuckles - p[f"{s}_wrist"], p[f"{s}_index"] - p[f"{s}_pinky"]
        )
    return out


def test_link_frames_equal_the_frames_built_one_by_one(rng):
    kp = rng.normal(size=(4, 7, len(ALL_KEYPOINTS), 3))
    frames, looped = link_frames(kp), _looped_frames(kp)
    for i, name in enumerate(ORIENTED_LINKS):
        np.testing.assert_allclose(frames[..., i, :, :], looped[name], atol=1e-12)
