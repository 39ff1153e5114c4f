"""Causal foot-contact detection on the scaled human, and the lock that stops a foot sliding.

A foot is in contact when its ankle is near the lowest height that ankle has reached so far
and moves slowly: the heel is down. (A toe on the floor is not enough: during push-off the
toe stays down while the heel rises, and a lock then would hold the foot flat.) While in
contact the foot's targets are frozen where contact began, flat on the floor with the
heading it had then; a locked foot is released when the ankle speeds up past the release
speed or the heel lifts. Everything uses the current and past frames only.
"""

from __future__ import annotations

import numpy as np

from bwm.retarget.config import ContactConfig

SIDES = ("left", "right")


class FootLock:
    """Contact state of both feet."""

    def __init__(self, config: ContactConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the stream."""
        self.locked = np.zeros(2, dtype=bool)
        self.lowest_z = np.full(2, np.inf)
        self._prev: np.ndarray | None = None

    def update(self, toe_w: np.ndarray, ankle_w: np.ndarray, dt_s: float) -> np.ndarray:
        """Update with the scaled toes and ankles (2, 3) (left, right); return which just locked.

        Returns:
            (2,) bool: feet whose lock started on this frame (the caller stores the anchor).
        """
        c = self.config
        self.lowest_z = np.minimum(self.lowest_z, ankle_w[:, 2])
        if self._prev is None:
            speed = np.zeros(2)
        else:
            moved = ankle_w[:, :2] - self._prev[:, :2]
            speed = np.sqrt(np.einsum("ij,ij->i", moved, moved)) / max(dt_s, 1e-6)
        self._prev = ankle_w.copy()
        height = ankle_w[:, 2] - self.lowest_z
        touch = (height < c.height_above_lowest_m) & (speed < c.max_speed_m_s)
        release = (speed > c.release_speed_m_s) | (height > 1.5 * c.height_above_lowest_m)
        started = touch & ~self.locked
        self.locked = (self.locked & ~release) | touch
        return started
