"""Causal foot-contact detection on the scaled human, and the lock that stops a foot sliding.

A foot is in contact when its ankle is near the lowest height that ankle has reached so far
and moves slowly: the heel is down. (A toe on the floor is not enough: during push-off the
toe stays down while the heel rises, and a lock then would hold the foot flat.) While in
contact the foot's targets are frozen where contact began, flat on the floor with the
heading it had then; a locked foot is released when the ankle speeds up past the release
speed or the heel lifts. Everything uses the current and past frames only.
"""

from __future__ import annotations

import math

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
        self._prev: list[list[float]] | None = None

    def update(self, toe_w: np.ndarray, ankle_w: np.ndarray, dt_s: float) -> np.ndarray:
        """Update with the scaled toes and ankles (2, 3) (left, right); return which just locked.

        Two feet: plain Python floats, which are several times faster than numpy calls on
        arrays of two.

        Returns:
            (2,) bool: feet whose lock started on this frame (the caller stores the anchor).
        """
        c = self.config
        started = np.zeros(2, dtype=bool)
        ankles, prev, dt_s = ankle_w.tolist(), self._prev, max(dt_s, 1e-6)
        for i, (x, y, z) in enumerate(ankles):
            lowest = min(float(self.lowest_z[i]), z)
            self.lowest_z[i] = lowest
            speed = 0.0 if prev is None else math.hypot(x - prev[i][0], y - prev[i][1]) / dt_s
            height = z - lowest
            touch = height < c.height_above_lowest_m and speed < c.max_speed_m_s
            release = speed > c.release_speed_m_s or height > 1.5 * c.height_above_lowest_m
            started[i] = touch and not self.locked[i]
            self.locked[i] = (self.locked[i] and not release) or touch
        self._prev = ankles
        return started
