"""Offscreen MP4 of a rollout with the reference ghost (skipped without headless OpenGL)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.conftest import standing_motion

from bwm.deploy.render import RenderCfg, RenderError, render_rollout, select_gl_backend


def _gl_or_skip() -> str:
    try:
        return select_gl_backend()
    except RenderError as exc:
        pytest.skip(str(exc))


def test_rollout_video_has_robot_and_ghost(plant, g1, tmp_path):
    import imageio.v2 as imageio

    _gl_or_skip()
    m = standing_motion(g1, num_frames=6)
    ref = np.stack(
        [plant.qpos_of(m.root_pos_w[i], m.root_quat_w[i], m.joint_pos[i]) for i in range(6)]
    )
    robot = ref.copy()
    robot[:, 0] += 0.6
    cfg = RenderCfg(width_px=160, height_px=120)
    out = render_rollout(plant.sim.models[0], robot, ref, tmp_path / "clip.mp4", cfg)
    frames = [f for f in imageio.get_reader(out)]
    assert len(frames) == 6 and frames[0].shape == (120, 160, 3)
    none = render_rollout(plant.sim.models[0], robot, robot, tmp_path / "alone.mp4", cfg)
    # The ghost adds translucent blue where only the robot was drawn.
    ghost = frames[3].astype(int) - next(iter(imageio.get_reader(none))).astype(int)
    assert (np.abs(ghost).sum(-1) > 30).sum() > 50
    assert not list(tmp_path.glob(".*tmp*"))
