"""Hand-made trajectories of real clips, recorded the way `bwm.eval.rollout` records them.

Forward kinematics of a hand-made motion on the G1 gives a robot trajectory whose verdict is
known by construction (standing still, replaying the reference, lying down, ...).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from bwm.eval import replay
from bwm.eval.config import EvalCfg
from bwm.eval.rollout import score
from bwm.motion.io import read_motion
from bwm.motion.motion import Motion
from bwm.motion.quat import rotation
from bwm.state import BodyIndex

CFG = EvalCfg()
DT = 0.02


def clip(samples, g1, name: str) -> Motion:
    """Sample clip `name` at 50 Hz."""
    m = read_motion(samples.path(samples.clip(name).motion), g1.joint_names)
    assert m.fps == pytest.approx(50.0)
    return m


def track(g1, g1_model, m: Motion) -> dict[str, torch.Tensor]:
    """Tracked-body trajectory of `m` (T, ...) as the rollout records it."""
    assert g1_model.robot.name == g1.name
    return replay.track(g1_model, m)


def data(robot: dict, ref: dict, plausible: dict | None = None) -> dict[str, torch.Tensor]:
    """One clip's `rollout_batch` record (batch 1), cut to the shorter trajectory."""
    t = min(len(robot["body_pos_w"]), len(ref["body_pos_w"]))
    d = {f"robot_{k}": v[None, :t] for k, v in robot.items()}
    d |= {f"ref_{k}": v[None, :t] for k, v in ref.items()}
    d["robot_joint_pos"] = robot["joint_pos"][None, :t]
    d["fired"], d["m2"] = torch.zeros(1, t, dtype=torch.bool), torch.zeros(1, t)
    d["valid"] = torch.ones(1, t, dtype=torch.bool)
    if plausible is not None:
        d["plausible_body_pos_w"] = plausible["body_pos_w"][None, :t]
    return d


def verdict(
    g1,
    robot: dict,
    ref: dict,
    split: str = "standard",
    cfg: EvalCfg = CFG,
    plausible: dict | None = None,
) -> dict:
    """The per-clip row `score` gives the robot trajectory against the reference."""
    return score(data(robot, ref, plausible), split, cfg, BodyIndex.of(g1), DT)[0]


def still(g1, m: Motion, frames: int, at: int = 0) -> Motion:
    """The default pose standing where `m` is at frame `at`, facing its heading there."""
    yaw = float(rotation(m.root_quat_w[at : at + 1]).as_euler("ZYX")[0, 0])
    quat = np.tile([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)], (frames, 1))
    root = np.tile([*m.root_pos_w[at, :2], g1.default_root_height_m], (frames, 1))
    return Motion(
        name="still",
        fps=m.fps,
        root_pos_w=root,
        root_quat_w=quat,
        joint_pos=np.tile(g1.default_joint_pos_rad, (frames, 1)),
        joint_names=m.joint_names,
    )


def concat(a: Motion, b: Motion) -> Motion:
    """`a` followed by `b`."""
    return replace(
        a,
        root_pos_w=np.concatenate([a.root_pos_w, b.root_pos_w]),
        root_quat_w=np.concatenate([a.root_quat_w, b.root_quat_w]),
        joint_pos=np.concatenate([a.joint_pos, b.joint_pos]),
    )


def fallen(g1, m: Motion, frames: int) -> Motion:
    """Lying on the back where the clip starts: pelvis 0.15 m high, pitched 90 degrees."""
    quat = rotation(np.array([[np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0]]))  # wxyz
    down = still(g1, m, frames)
    root = down.root_pos_w.copy()
    root[:, 2] = 0.15
    return replace(
        down, root_pos_w=root, root_quat_w=np.tile(quat.as_quat(scalar_first=True), (frames, 1))
    )
