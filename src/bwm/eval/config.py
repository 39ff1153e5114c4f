"""How evaluation runs and judges: the criteria's thresholds and the rollout setup.

Every threshold of every success criterion is a field here (bwm's own in `EvalCfg`, the
published ones in `SonicCfg` and `HumanoidGptCfg`), so Table 3 can print them and the result
JSON record them; `docs/evaluation.md` says where each value comes from.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

from bwm.filter import R_SAFE

CRITERIA = ("bwm", "sonic", "humanoid-gpt")
"""The success criteria every clip is judged by: bwm's own first, then the published ones."""


def success_key(criterion: str) -> str:
    """The per-clip row field holding a criterion's verdict: `success`, `success_sonic`, ..."""
    return "success" if criterion == "bwm" else "success_" + criterion.replace("-", "_")


@dataclass(frozen=True, kw_only=True)
class SonicCfg:
    """SONIC's evaluation terminations; the anchor is the pelvis.

    From GR00T whole-body control (NVlabs/GR00T-WholeBodyControl),
    `gear_sonic/config/manager_env/terminations/tracking/eval.yaml`, which
    `gear_sonic/eval_exp.py` adds to every evaluation run.
    """

    anchor_height_m: float = 0.25  # eval.yaml anchor_pos.threshold
    """A frame fails when the pelvis's world height differs from the reference's by more."""
    anchor_ori_sq_rad2: float = 1.0  # eval.yaml anchor_ori_full.threshold
    """... or the squared angle of the world-frame pelvis rotation error exceeds this (yaw
    included)."""
    end_effector_height_m: float = 0.25  # eval.yaml ee_body_pos.threshold
    """... or any ankle-roll or wrist-yaw link's world height differs by more."""

    def __post_init__(self) -> None:
        if min(asdict(self).values()) <= 0:
            raise ValueError(f"SONIC thresholds must be > 0: {self}")


@dataclass(frozen=True, kw_only=True)
class HumanoidGptCfg:
    """Humanoid-GPT's evaluation termination, on the pelvis and the torso link.

    From GalaxyGeneralRobotics/Humanoid-GPT, `tracking/metrics.py`
    (`check_termination_conditions`, used by `scripts/eval_parallel.py`): each side's links in
    that side's own heading frame.
    """

    height_m: float = 0.25  # metrics.py: err_height > 0.25
    """A frame fails when the vertical component of the pelvis's or torso's pose error
    exceeds this."""
    rotation_rad: float = 1.0  # metrics.py: theta > 1
    """... or the angle of the pelvis's or torso's rotation error exceeds this."""

    def __post_init__(self) -> None:
        if min(asdict(self).values()) <= 0:
            raise ValueError(f"Humanoid-GPT thresholds must be > 0: {self}")


@dataclass(frozen=True, kw_only=True)
class EvalCfg:
    """How a split is evaluated and when a frame fails."""

    r_safe: float = R_SAFE  # paper 4.1: evaluated at the deployment radius
    """Safety radius of the BWM's filter (inf: filter off)."""
    batch_envs: int = 8
    """Clips rolled out together in one environment batch."""
    workers: int = 2
    """Processes (each with its own MuJoCo environment batch)."""
    seed: int = 0
    """Seed of the fallen-pose draws and of the pushes."""
    backend: Literal["local", "ray"] = "local"
    """A local process pool, or the same chunks as Ray tasks (`RAY_ADDRESS` names a cluster;
    local Ray when unset; needs the `ray` extra)."""
    # Down: absolute, the robot alone (decides `fell`, OOD survival and falls under pushes).
    down_height_m: float = 0.3
    """The robot is down when its pelvis is less than this above its lower foot (ankle-roll
    link): standing is about 0.7 m, a deep crouch or a bend to lift a box 0.4-0.45 m, lying
    or sitting on the ground under 0.25 m."""
    down_tilt_rad: float = 1.0
    """... or its torso link tilts from the world vertical by more (57 degrees; lying is
    1.57)."""
    down_grace_s: float = 0.5
    """Being down is excused within this long of a frame where the reference is down too, so
    a get-up or a deep bend followed a little late is not a fall."""
    # Relative fall terms: the training terminations (mjlab / BeyondMimic), kept as deviation.
    fall_height_m: float = 0.25
    """A frame fails when the root height differs from the reference's by more."""
    fall_tilt: float = 0.8
    """... or the z component of gravity in the root frame differs by more."""
    fall_end_effector_height_m: float = 0.25
    """... or any end effector's height differs by more."""
    # Deviation terms: the body must do what the reference does (paper 4.1).
    pose_error_m: float = 0.25
    """... or the mean over the tracked links of the root-relative, heading-aligned keypoint
    error exceeds this."""
    heading_error_rad: float = 0.5
    """... or the pelvis's heading (yaw) differs from the reference's by more: 29 degrees, past
    a walk's yaw sway (0.1-0.2 rad) and a small part of the 270- and 360-degree in-place turns, so
    standing still through a turn fails within its first quarter."""
    displacement_window_s: float = 2.0
    """Window of the displacement term."""
    displacement_error_m: float = 0.5
    """... or the root's horizontal displacement over the last window differs from the
    reference's by more (stopping, turning the wrong way, falling behind)."""
    terrain_root_error_m: float = 0.25
    """... or, on Terrain only, the world-frame root position error exceeds this."""
    recovery_hold_s: float = 2.0
    """Fall split: the last this-many seconds must pass the whole criterion."""
    # OOD survival: never down, and not frozen while the reference moves.
    freeze_window_s: float = 1.0
    """Window of the freeze test."""
    freeze_step_s: float = 0.1
    """Path lengths are summed over steps this long, so sub-step jitter adds no path."""
    freeze_ref_path_m: float = 0.2
    """A window counts when the plausible reference's keypoints travel more than this (mean
    over keypoints; walks travel 0.6-1.2 m per second, standing under 0.05 m)."""
    freeze_fraction: float = 0.15
    """... and the robot is frozen there when its keypoints travel less than this fraction
    of the reference's (a normal-speed walk on a 4x reference still travels 0.25 of it)."""
    # Pushes (`bwm eval --perturb`).
    push_seeds: int = 5
    """Push schedules per clip."""
    push_interval_s: tuple[float, float] = (2.0, 4.0)
    """Time between pushes (uniform)."""
    push_force_n: tuple[float, float] = (100.0, 200.0)
    """Horizontal force on the pelvis (uniform magnitude, uniform direction)."""
    push_duration_s: float = 0.1
    """How long each push lasts (200 N for 0.1 s is 0.57 m/s on the 35 kg G1)."""
    sonic: SonicCfg = field(default_factory=SonicCfg)
    """SONIC's criterion, computed beside bwm's."""
    humanoid_gpt: HumanoidGptCfg = field(default_factory=HumanoidGptCfg)
    """Humanoid-GPT's criterion, computed beside bwm's."""

    def __post_init__(self) -> None:
        if self.batch_envs < 1 or self.workers < 1 or self.push_seeds < 1:
            raise ValueError("batch_envs, workers and push_seeds must be >= 1")
        positive = (
            self.down_height_m,
            self.down_tilt_rad,
            self.fall_height_m,
            self.fall_tilt,
            self.fall_end_effector_height_m,
            self.pose_error_m,
            self.heading_error_rad,
            self.displacement_window_s,
            self.displacement_error_m,
            self.terrain_root_error_m,
            self.recovery_hold_s,
            self.freeze_window_s,
            self.freeze_step_s,
            self.freeze_ref_path_m,
            self.freeze_fraction,
            self.push_duration_s,
        )
        if min(positive) <= 0 or self.r_safe <= 0 or self.down_grace_s < 0:
            raise ValueError(f"thresholds, windows and r_safe must be > 0: {self}")
        if self.freeze_fraction >= 1 or self.freeze_step_s > self.freeze_window_s:
            raise ValueError(
                f"freeze_fraction must be < 1 and freeze_step_s <= freeze_window_s: {self}"
            )

    def thresholds(self) -> dict[str, float]:
        """The bwm criterion's and the pushes' fields (for reports and the result JSON)."""
        skip = {"r_safe", "batch_envs", "workers", "seed", "backend", "sonic", "humanoid_gpt"}
        out = {k: v for k, v in asdict(self).items() if k not in skip}
        out["r_safe"] = "inf" if math.isinf(self.r_safe) else self.r_safe
        return out

    def criteria(self) -> dict[str, dict[str, float]]:
        """Every criterion's thresholds by name (`CRITERIA`), pushes left out."""
        ours = {k: v for k, v in self.thresholds().items() if not k.startswith("push")}
        return {"bwm": ours, "sonic": asdict(self.sonic), "humanoid-gpt": asdict(self.humanoid_gpt)}
