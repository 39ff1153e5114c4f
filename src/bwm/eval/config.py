"""How evaluation runs and judges: the deviation criterion's thresholds and the rollout setup.

Every threshold of the success criterion is a field here, so Table 3 can print them and the
result JSON record them; `docs/evaluation.md` says where each value comes from.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

from bwm.filter import R_SAFE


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
    # Fall terms: the training terminations (mjlab / BeyondMimic), kept as the fall test.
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
    displacement_window_s: float = 2.0
    """Window of the displacement term."""
    displacement_error_m: float = 0.5
    """... or the root's horizontal displacement over the last window differs from the
    reference's by more (stopping, turning the wrong way, falling behind)."""
    terrain_root_error_m: float = 0.25
    """... or, on Terrain only, the world-frame root position error exceeds this."""
    recovery_hold_s: float = 2.0
    """Fall split: the last this-many seconds must pass the whole criterion."""
    # Pushes (`bwm eval --perturb`).
    push_seeds: int = 5
    """Push schedules per clip."""
    push_interval_s: tuple[float, float] = (2.0, 4.0)
    """Time between pushes (uniform)."""
    push_force_n: tuple[float, float] = (100.0, 200.0)
    """Horizontal force on the pelvis (uniform magnitude, uniform direction)."""
    push_duration_s: float = 0.1
    """How long each push lasts (200 N for 0.1 s is 0.57 m/s on the 35 kg G1)."""

    def __post_init__(self) -> None:
        if self.batch_envs < 1 or self.workers < 1 or self.push_seeds < 1:
            raise ValueError("batch_envs, workers and push_seeds must be >= 1")
        positive = (
            self.fall_height_m,
            self.fall_tilt,
            self.fall_end_effector_height_m,
            self.pose_error_m,
            self.displacement_window_s,
            self.displacement_error_m,
            self.terrain_root_error_m,
            self.recovery_hold_s,
            self.push_duration_s,
        )
        if min(positive) <= 0 or self.r_safe <= 0:
            raise ValueError(f"thresholds, windows and r_safe must be > 0: {self}")

    def thresholds(self) -> dict[str, float]:
        """The criterion's fields (for reports and the result JSON)."""
        skip = {"r_safe", "batch_envs", "workers", "seed", "backend"}
        out = {k: v for k, v in asdict(self).items() if k not in skip}
        out["r_safe"] = "inf" if math.isinf(self.r_safe) else self.r_safe
        return out
