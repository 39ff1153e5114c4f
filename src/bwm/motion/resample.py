"""Resampling a clip to another frame rate: linear for positions and joints, slerp for the root."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Slerp

from bwm.motion.motion import Motion
from bwm.motion.quat import continuous, rotation


def resample_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Output sample times in seconds covering [0, (num_frames - 1) / fps_in]."""
    duration = (num_frames - 1) / fps_in
    count = int(np.floor(duration * fps_out + 1e-9)) + 1
    return np.arange(count) / fps_out


def resample(motion: Motion, fps: float) -> Motion:
    """`motion` at `fps`; frames that coincide in time keep their exact values."""
    t_in = np.arange(motion.num_frames) / motion.fps
    t_out = resample_times(motion.num_frames, motion.fps, fps)
    t_out = np.minimum(t_out, t_in[-1])

    def lerp(x: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t_out, t_in, x[:, j]) for j in range(x.shape[1])], axis=1)

    slerp = Slerp(t_in, rotation(continuous(motion.root_quat_w)))
    quat = slerp(t_out).as_quat(scalar_first=True)
    return Motion(
        name=motion.name,
        fps=float(fps),
        root_pos_w=lerp(motion.root_pos_w),
        root_quat_w=continuous(quat),
        joint_pos=lerp(motion.joint_pos),
        joint_names=motion.joint_names,
        source=motion.source,
        meta=dict(motion.meta, resampled_from_fps=motion.fps),
    )
