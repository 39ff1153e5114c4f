"""A G1 clip turned into a "human" capture by the G1's own kinematics retargets back to itself."""

from __future__ import annotations

import numpy as np
import pytest
from tests.retarget.human import as_human, keypoint_error_m

from bwm.motion.io import read_motion
from bwm.retarget.clip import retarget_human
from bwm.retarget.config import default_config


@pytest.mark.samples
@pytest.mark.parametrize("clip", ["jog_forward_loop_003__A021", "sub3_largebox_003_mj"])
def test_g1_clip_retargets_to_itself(samples, g1, rt_model, clip):
    entry = next(c for c in samples.clips if c.name == clip)
    motion = read_motion(samples.path(entry.motion), g1.joint_names).slice(0, 150)
    human = as_human(rt_model, motion)
    out, report = retarget_human(g1, human, default_config(), height_m=1.32)
    assert report.rejected == {} and out.num_frames == motion.num_frames
    err = keypoint_error_m(rt_model, out, human)
    assert err.mean() < 0.01, f"mean keypoint error {100 * err.mean():.2f} cm"
    assert np.percentile(err, 95) < 0.03
    # The root (what a tracker follows) comes back too.
    assert np.linalg.norm(out.root_pos_w - motion.root_pos_w, axis=-1).mean() < 0.01
