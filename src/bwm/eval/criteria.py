"""Absolute falls, the OOD freeze test and the published success criteria, as pure functions.

Every function takes recorded trajectories batched over clips and frames, (B, T, ...), and
returns per-frame values (B, T); which frames count (`valid`, the Fall split's final window)
is the caller's business. `data` holds what `bwm.eval.rollout.rollout_batch` records:
`{robot,ref}_body_pos_w` (B, T, K, 3) on the tracked bodies, `{robot,ref}_root_mat_w` and
`{robot,ref}_torso_mat_w` (B, T, 3, 3), rotation matrices whose columns are the body's axes.
Body indices come from a `bwm.state.BodyIndex` (looked up by name from the robot record).

- `down` / `fell_frames`: the robot is on the ground or folded over, whatever the reference
  does (pelvis height above the lower foot, torso tilt from the world vertical); a frame
  counts as a fall only when the reference is not down itself near that time.
- `frozen_frames`: the robot stands still while the reference moves (the OOD split's
  survival test must not pass a policy that ignores every command).
- `sonic_failures`, `humanoid_gpt_failures`: the published trackers' own evaluation
  terminations, written from their definitions (sources and thresholds in
  `bwm.eval.config.SonicCfg` / `HumanoidGptCfg` and `docs/evaluation.md`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from bwm.eval.config import EvalCfg, HumanoidGptCfg, SonicCfg
from bwm.state import BodyIndex

SONIC_TERMS = ("anchor_height", "anchor_ori", "end_effector_height")
"""SONIC's evaluation terminations (eval.yaml: anchor_pos, anchor_ori_full, ee_body_pos)."""
HUMANOID_GPT_TERMS = ("height", "rotation")
"""Humanoid-GPT's evaluation terminations on the pelvis and the torso."""
OOD_TERMS = ("down", "frozen")
"""What fails a clip on the OOD split: a fall, or standing still while the reference moves."""


def yaw_rad(mat_w: Tensor) -> Tensor:
    """Heading of a body: the angle of its x axis projected on the ground, (..., 3, 3) -> (...)."""
    return torch.atan2(mat_w[..., 1, 0], mat_w[..., 0, 0])


def wrap_rad(angle: Tensor) -> Tensor:
    """Angles wrapped into (-pi, pi]."""
    return torch.atan2(torch.sin(angle), torch.cos(angle))


def rotation_angle_rad(a_mat: Tensor, b_mat: Tensor) -> Tensor:
    """Angle in [0, pi] of the rotation a^T b between two orientations, (..., 3, 3) -> (...).

    From 2 sin(theta) = |vee(E - E^T)| and 2 cos(theta) = tr(E) - 1, which stays accurate at
    small angles where an arccos of the trace does not.
    """
    e = a_mat.transpose(-1, -2) @ b_mat
    vee = torch.stack(
        [e[..., 2, 1] - e[..., 1, 2], e[..., 0, 2] - e[..., 2, 0], e[..., 1, 0] - e[..., 0, 1]], -1
    )
    trace = e[..., 0, 0] + e[..., 1, 1] + e[..., 2, 2]
    return torch.atan2(vee.norm(dim=-1), trace - 1.0)


def tilt_rad(mat_w: Tensor) -> Tensor:
    """Angle between a body's z axis and the world vertical, (..., 3, 3) -> (...)."""
    return torch.acos(mat_w[..., 2, 2].clamp(-1.0, 1.0))


def height_above_feet_m(body_pos_w: Tensor, bodies: BodyIndex) -> Tensor:
    """Pelvis height above the lower foot (ankle-roll link origin), (B, T, K, 3) -> (B, T)."""
    feet_z = body_pos_w[:, :, bodies.feet, 2].amin(-1)
    return body_pos_w[:, :, bodies.root, 2] - feet_z


def down(body_pos_w: Tensor, torso_mat_w: Tensor, bodies: BodyIndex, cfg: EvalCfg) -> Tensor:
    """Frames (B, T) where a body is down: pelvis too low above its feet, or torso tilted over.

    Args:
        body_pos_w: Tracked bodies (B, T, K, 3).
        torso_mat_w: Torso link orientation (B, T, 3, 3).
        bodies: Where the pelvis and feet are among the tracked bodies.
        cfg: `down_height_m`, `down_tilt_rad`.
    """
    low = height_above_feet_m(body_pos_w, bodies) < cfg.down_height_m
    return low | (tilt_rad(torso_mat_w) > cfg.down_tilt_rad)


def dilate(mask: Tensor, frames: int) -> Tensor:
    """True within `frames` frames (either side) of a True frame, (B, T) bool -> (B, T) bool."""
    if frames <= 0:
        return mask
    x = mask.float()[:, None]
    return F.max_pool1d(x, 2 * frames + 1, stride=1, padding=frames)[:, 0] > 0.5


def fell_frames(data: dict[str, Tensor], bodies: BodyIndex, cfg: EvalCfg, dt_s: float) -> Tensor:
    """Frames (B, T) where the robot is down and the reference is not down within the grace.

    The test is absolute (the robot's own posture), so an upright robot that lags a jog has
    not fallen; the reference only excuses being down where it is down itself (a get-up clip
    lying on the ground, a bend to lift a box), `down_grace_s` either side.
    """
    robot = down(data["robot_body_pos_w"], data["robot_torso_mat_w"], bodies, cfg)
    ref = down(data["ref_body_pos_w"], data["ref_torso_mat_w"], bodies, cfg)
    return robot & ~dilate(ref, round(cfg.down_grace_s / dt_s))


def path_length_m(pos_w: Tensor, window: int, step: int) -> Tensor:
    """Mean over keypoints of the path travelled over the last `window` frames, (B, T) m.

    The path is summed over hops of `step` frames (t, t - step, ..., t - window), so jitter
    faster than a hop adds nothing; hops reaching before frame 0 are left out.

    Args:
        pos_w: Keypoints (B, T, K, 3).
        window: Frames looked back.
        step: Frames per hop (divides the window into window // step hops).
    """
    b, t = pos_w.shape[:2]
    now = torch.arange(t, device=pos_w.device)
    hop = (pos_w - pos_w[:, (now - step).clamp_min(0)]).norm(dim=-1).mean(-1)  # (B, T)
    total = torch.zeros(b, t, dtype=pos_w.dtype, device=pos_w.device)
    for j in range(window // step):
        at = now - j * step
        total = total + torch.where(at - step >= 0, hop[:, at.clamp_min(0)], 0.0)
    return total


def frozen_frames(
    robot_pos_w: Tensor, plausible_pos_w: Tensor, cfg: EvalCfg, dt_s: float
) -> Tensor:
    """Frames (B, T) ending a window where the reference moves and the robot hardly does.

    A window (the last `freeze_window_s`) counts when the plausible reference's keypoints
    travel more than `freeze_ref_path_m`; the robot is frozen there when its own travel less
    than `freeze_fraction` of that. Only full windows are judged.

    Args:
        robot_pos_w: The robot's keypoints (B, T, K, 3).
        plausible_pos_w: The plausible reference's keypoints (B, T, K, 3).
        cfg: The freeze fields.
        dt_s: Frame period.
    """
    window = max(1, round(cfg.freeze_window_s / dt_s))
    step = max(1, round(cfg.freeze_step_s / dt_s))
    ref = path_length_m(plausible_pos_w, window, step)
    robot = path_length_m(robot_pos_w, window, step)
    full = torch.arange(ref.shape[1], device=ref.device) >= window
    return full & (ref > cfg.freeze_ref_path_m) & (robot < cfg.freeze_fraction * ref)


def sonic_failures(data: dict[str, Tensor], bodies: BodyIndex, cfg: SonicCfg) -> dict[str, Tensor]:
    """SONIC's evaluation terminations per frame (B, T), in `SONIC_TERMS` order.

    From GR00T whole-body control (`gear_sonic/envs/manager_env/mdp/terminations.py`): the
    anchor (pelvis) world-height error, the squared angle of the full world-frame anchor
    rotation error (its heading included), and the world-height error of each ankle-roll and
    wrist-yaw link. (SONIC compares each link's height with the reference re-anchored on the
    robot's pelvis in xy and heading only, which leaves the reference's own height.)
    """
    rp, fp = data["robot_body_pos_w"], data["ref_body_pos_w"]
    root, ee = bodies.root, bodies.end_effectors
    ori = rotation_angle_rad(data["ref_root_mat_w"], data["robot_root_mat_w"])
    ee_err = (rp[:, :, ee, 2] - fp[:, :, ee, 2]).abs()
    return {
        "anchor_height": (rp[:, :, root, 2] - fp[:, :, root, 2]).abs() > cfg.anchor_height_m,
        "anchor_ori": ori.square() > cfg.anchor_ori_sq_rad2,
        "end_effector_height": (ee_err > cfg.end_effector_height_m).any(-1),
    }


def _in_heading_frame(pos_w: Tensor, mat_w: Tensor, root_pos_w: Tensor, root_yaw: Tensor):
    """Poses (B, T, N, 3) / (B, T, N, 3, 3) in Humanoid-GPT's navigation frame.

    That frame sits on the ground under the root and is turned by the root's heading.
    """
    c, s = torch.cos(root_yaw), torch.sin(root_yaw)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    heading = torch.stack([c, -s, zero, s, c, zero, zero, zero, one], -1)
    heading = heading.reshape(*c.shape, 1, 3, 3)  # (B, T, 1, 3, 3), columns the frame's axes
    origin = torch.cat([root_pos_w[..., :2], torch.zeros_like(root_pos_w[..., 2:])], -1)
    rel = (pos_w - origin[:, :, None])[..., None]
    return (heading.transpose(-1, -2) @ rel)[..., 0], heading.transpose(-1, -2) @ mat_w


def humanoid_gpt_failures(
    data: dict[str, Tensor], bodies: BodyIndex, cfg: HumanoidGptCfg
) -> dict[str, Tensor]:
    """Humanoid-GPT's evaluation terminations per frame (B, T), in `HUMANOID_GPT_TERMS` order.

    From `tracking/metrics.py` (`check_termination_conditions`): each side's pelvis and torso
    link are taken in that side's navigation frame (on the ground under its pelvis, turned by
    the pelvis's heading); the error pose is robot^-1 * reference; a frame fails when, for the
    pelvis or the torso, the z component of its translation (in the robot link's frame)
    exceeds `height_m` or the angle of its rotation exceeds `rotation_rad`. Their evaluation
    also right-multiplies by the inverse of the first frame's error; here every rollout but
    the Fall split's starts on the reference, where that is the identity, so it is left out.
    """
    ids = torch.tensor([bodies.root, bodies.torso])
    poses = {}
    for side in ("robot", "ref"):
        pos = data[f"{side}_body_pos_w"]
        mats = torch.stack([data[f"{side}_root_mat_w"], data[f"{side}_torso_mat_w"]], 2)
        poses[side] = _in_heading_frame(
            pos[:, :, ids], mats, pos[:, :, bodies.root], yaw_rad(data[f"{side}_root_mat_w"])
        )
    (rp, rm), (fp, fm) = poses["robot"], poses["ref"]
    t_err = (rm.transpose(-1, -2) @ (fp - rp)[..., None])[..., 0]
    angle = rotation_angle_rad(rm, fm)
    return {
        "height": (t_err[..., 2].abs() > cfg.height_m).any(-1),
        "rotation": (angle > cfg.rotation_rad).any(-1),
    }
