"""The 3.5 schedule: when phase 2 starts, and the fallen-inclination curriculum.

Both are driven by the runner once per iteration from the logged statistics; neither touches
the environment itself (the runner rebuilds it at the switch and hands the ceiling over).
"""

from __future__ import annotations

from collections import deque

from bwm.train.config import FallenCurriculumCfg, ScheduleCfg


def should_switch(cfg: ScheduleCfg, phase: int, iteration: int, stats: dict[str, float]) -> bool:
    """Whether phase 2 starts after `iteration` iterations, given the last iteration's stats.

    At `switch_iteration`, or earlier when the mean tracking reward per step
    (`reward/tracking`) reaches `switch_tracking_reward`.
    """
    if not cfg.enabled or phase != 1:
        return False
    reward = stats.get("reward/tracking")
    by_reward = cfg.switch_tracking_reward is not None and reward is not None
    return iteration >= cfg.switch_iteration or (by_reward and reward >= cfg.switch_tracking_reward)


class FallenCurriculum:
    """The ceiling on fallen starts' trunk inclination, raised by recovery success.

    Each iteration adds the number of fallen-start episodes that finished and how many of them
    had recovered (their recovery gate reached 1); when the last K iterations hold at least
    `min_episodes` of them and the recovered share reaches `recovery_rate`, the ceiling rises by
    `step_rad` (up to `max_rad`) and the window starts over.
    """

    def __init__(self, cfg: FallenCurriculumCfg, max_rad: float) -> None:
        """Start at `cfg.start_rad` (or at `max_rad` when the curriculum is off)."""
        self.cfg, self.max_rad = cfg, max_rad
        self.ceiling_rad = min(cfg.start_rad, max_rad) if cfg.enabled else max_rad
        self.window: deque[tuple[float, float]] = deque(maxlen=cfg.window_iterations)

    def rate(self) -> float | None:
        """Recovered share of the fallen episodes in the window (None with too few)."""
        episodes = sum(e for e, _ in self.window)
        if episodes < max(self.cfg.min_episodes, 1):
            return None
        return sum(r for _, r in self.window) / episodes

    def update(self, episodes: float, recovered: float) -> bool:
        """Add one iteration's counts; returns True when the ceiling rose."""
        if not self.cfg.enabled or self.ceiling_rad >= self.max_rad:
            return False
        self.window.append((episodes, recovered))
        rate = self.rate()
        if rate is None or rate < self.cfg.recovery_rate:
            return False
        self.ceiling_rad = min(self.ceiling_rad + self.cfg.step_rad, self.max_rad)
        self.window.clear()
        return True

    def state(self) -> dict:
        """What a resume needs."""
        return {"ceiling_rad": self.ceiling_rad, "window": list(self.window)}

    def load_state(self, state: dict) -> None:
        """Restore `state`."""
        self.ceiling_rad = state["ceiling_rad"]
        self.window = deque(map(tuple, state["window"]), maxlen=self.cfg.window_iterations)
