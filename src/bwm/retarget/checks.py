"""Rejection of bad human frames, before they reach the IK.

A rejected frame is never retargeted: the retargeter holds its previous output and counts the
reason, offline and live alike. The kinds:

- `missing_joint`: a keypoint the retargeter needs is absent (NaN), e.g. an occluded marker;
- `non_finite`: a coordinate is infinite;
- `teleport`: a keypoint moved faster than `FrameChecks.max_speed_m_s` since the last accepted
  frame (a tracking swap or a recentred capture);
- `bone_length`: a limb is longer or shorter than on the first accepted frame by more than
  `FrameChecks.bone_tolerance` (a mislabelled joint). After `FrameChecks.rebase_after_frames`
  such rejections in a row the limbs are measured anew (the first frame was the bad one, or
  the performer changed), so a stream is never rejected for good.
"""

from __future__ import annotations

import numpy as np

from bwm.retarget.config import FrameChecks
from bwm.retarget.skeleton import ALL_KEYPOINTS, KEYPOINTS

REJECT_REASONS = ("missing_joint", "non_finite", "teleport", "bone_length")
"""Every reason a human frame can be rejected for."""

_LIMBS = tuple(
    (f"{s}_{a}", f"{s}_{b}")
    for s in ("left", "right")
    for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist"))
)
_REQUIRED = np.array([ALL_KEYPOINTS.index(k) for k in KEYPOINTS])
_LIMB_IDX = np.array([[ALL_KEYPOINTS.index(a), ALL_KEYPOINTS.index(b)] for a, b in _LIMBS])


def limb_lengths(kp: np.ndarray) -> np.ndarray:
    """Lengths of the eight limb segments, (..., K, 3) -> (..., 8)."""
    d = kp[..., _LIMB_IDX[:, 0], :] - kp[..., _LIMB_IDX[:, 1], :]
    return np.sqrt(np.einsum("...i,...i->...", d, d))


class FrameChecker:
    """Stateful checks of a human keypoint stream (remembers the last accepted frame)."""

    def __init__(self, checks: FrameChecks) -> None:
        self.checks = checks
        self.reset()

    def reset(self) -> None:
        """Forget the stream (the next frame is judged on its own)."""
        self._last: np.ndarray | None = None
        self._last_t = 0.0
        self._limbs: np.ndarray | None = None
        self._bone_rejections = 0

    def check(self, kp_w: np.ndarray, t_s: float) -> str | None:
        """The reason to reject keypoints (K, 3) at time `t_s`, or None to accept them.

        Accepting updates the state; rejecting leaves it as it was.
        """
        req = kp_w[_REQUIRED]
        if not np.isfinite(req).all():
            return "missing_joint" if np.isnan(req).any() else "non_finite"
        limbs = limb_lengths(kp_w)
        if self._last is not None:
            dt = max(t_s - self._last_t, 1e-6)
            moved = req - self._last
            # The fastest keypoint's squared step against the squared speed limit.
            if np.einsum("ij,ij->i", moved, moved).max() > (self.checks.max_speed_m_s * dt) ** 2:
                return "teleport"
            assert self._limbs is not None  # set with the first accepted frame, like _last
            ratio = limbs / self._limbs
            if np.abs(ratio - 1.0).max() > self.checks.bone_tolerance:
                self._bone_rejections += 1
                if self._bone_rejections <= self.checks.rebase_after_frames:
                    return "bone_length"
                self._limbs = np.maximum(limbs, 1e-6)
        else:
            self._limbs = np.maximum(limbs, 1e-6)
        self._bone_rejections = 0
        self._last, self._last_t = req.copy(), t_s
        return None
