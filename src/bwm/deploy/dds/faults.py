"""Faults the sim bridge can inject into the LowState stream, to test the deploy side's reaction.

`FaultCfg.kind`, from `after_s` seconds after the first command on:
  drop     publish each state with probability 1 - `drop_share`;
  delay    publish each state later and later (a queue), up to `delay_ms`;
  freeze   publish the same state again and again (same tick, same values);
  corrupt  put NaN into joint 3's position (the CRC stays valid);
  crc      publish states whose CRC is wrong;
  die      the bridge process exits at once (no goodbye).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import Literal

import numpy as np

FaultKind = Literal["none", "drop", "delay", "freeze", "corrupt", "crc", "die"]


@dataclass(frozen=True, kw_only=True)
class FaultCfg:
    """One injected fault."""

    kind: FaultKind = "none"
    """Which fault (module docstring)."""
    after_s: float = 1.0
    """Seconds after the first command before the fault starts."""
    drop_share: float = 0.5
    """With `drop`: share of states not published."""
    delay_ms: float = 100.0
    """With `delay`: how late each state is published."""
    seed: int = 0
    """Random seed of `drop`."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.drop_share <= 1.0 and self.delay_ms >= 0 and self.after_s >= 0):
            raise ValueError(f"bad fault config: {self}")


class FaultInjector:
    """Turns each state the bridge would publish into the bytes it does publish (or none)."""

    def __init__(self, cfg: FaultCfg) -> None:
        """Start inactive; `filter` applies the fault once `after_s` has passed."""
        self.cfg = cfg
        self._rng = np.random.default_rng(cfg.seed)
        self._queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self._frozen: bytes | None = None
        self._onset_s: float | None = None
        self.injected = 0

    def active(self, since_start_s: float | None) -> bool:
        """Whether the fault is on (`since_start_s`: None before the first command)."""
        return (
            self.cfg.kind != "none"
            and since_start_s is not None
            and since_start_s >= self.cfg.after_s
        )

    def corrupt_message(self, msg: dict) -> None:
        """With `corrupt`: the field to spoil, before the CRC is computed."""
        msg["motor_state.q"][3] = np.nan

    def filter(self, data: bytes, now_s: float, on: bool) -> list[bytes]:
        """The samples to publish now instead of `data` (the state just built)."""
        kind = self.cfg.kind
        if not on:
            self._frozen = data
            return [data]
        self.injected += 1
        if kind == "drop":
            return [] if self._rng.random() < self.cfg.drop_share else [data]
        if kind == "delay":
            if self._onset_s is None:
                self._onset_s = now_s
            # The delay grows at half the clock's rate up to `delay_ms`, so states keep coming
            # (no gap) while they grow old, as behind a filling network buffer.
            late_s = min(self.cfg.delay_ms * 1e-3, 0.5 * (now_s - self._onset_s))
            self._queue.append((now_s + late_s, data))
            out = []
            while self._queue and self._queue[0][0] <= now_s:
                out.append(self._queue.popleft()[1])
            return out
        if kind == "freeze":
            return [self._frozen if self._frozen is not None else data]
        if kind == "crc":
            return [data[:-4] + bytes(b ^ 0xFF for b in data[-4:])]
        return [data]
