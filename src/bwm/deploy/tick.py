"""When the live loop steps: on a new frame's arrival, or on a phase-locked or fixed clock.

A 50 Hz loop polling a 50 Hz stream makes each frame wait for the next tick. The phase lock
(`bwm.deploy.phase`) aims a 20 ms clock shortly after the frames; a frame readied at a varying
time (a retargeter's IK) that misses its aim still waits a whole period. Arrival ticks instead
step when a new frame is ready, within bounds: after a step due at `t0`, the next one is due

- when the first frame not yet stepped on became ready, but not before `t0 + min_period_s`
  (a frame inside the minimum period, or a burst or flood of them, waits for it: the loop
  never steps faster than 1 / min_period_s, whatever arrives);
- at `t0 + max_period_s` if no frame came by then (a late or lost frame): the step runs on the
  held command;
- at `t0 + period` (the control period) if the previous step brought no frame either: an
  absent or stalled stream leaves the loop free-running at exactly the control rate, as the
  fixed clock does.

The simulated plant advances one control period per step, so with a 50 Hz stream sim time
tracks wall time on average. Due times are counted from the previous due time, not from when
the step actually began, so a late wake-up does not move the schedule; a step that overran
(ended more than a control period after it was due) re-bases it: the next step is due no
sooner than the overrun's end, so one late step is counted once, not again for each frame
that waited for it.

`arrival_due_s` is the decision, a pure function of times (tested with hand-computed cases);
`wait_until_due` waits on the source's frame signal with that deadline as the timeout (a timed
read of the stream process's queue, which sleeps on its pipe, or a condition variable for an
in-process server): no busy waiting, and no step before the decision says so.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class TickMode(enum.Enum):
    """How the loop times its steps against a streamed command."""

    ARRIVAL = "arrival"
    """Step when a new frame is ready, no sooner than min and no later than max period."""
    PHASE = "phase"
    """A clock of the control period whose phase is slewed towards the stream's."""
    CLOCK = "clock"
    """A fixed clock of the control period (file replay always runs on it)."""


@dataclass(frozen=True, kw_only=True)
class TickCfg:
    """When the loop steps (module docstring)."""

    mode: TickMode = TickMode.PHASE
    """Arrival ticks, the phase-locked clock (`LoopCfg.phase_lock`) or the fixed clock, for a
    source that streams (one with `wait_frame`); any other source runs on the fixed clock.
    The phase lock is the default: it is the mode the abuse benchmark was run with on a quiet
    machine (docs/untrusted_inputs.md); arrival ticks cut the latency of human frames but
    have no such run yet (docs/retargeting.md)."""
    min_period_s: float = 0.015
    """Arrival ticks: the shortest time from one step's due time to the next's."""
    max_period_s: float = 0.030
    """Arrival ticks: the longest wait for a new frame after a step that brought one; the step
    then runs on the held command. Half a period of slack over the nominal 20 ms: a
    retargeted stream's frames are ready at arrival plus the IK time, which varies by several
    milliseconds (docs/retargeting.md), and a frame that misses this bound waits a further
    minimum period; 25 ms made 2-4 % of human frames miss it, 30 ms under 1 %."""

    def __post_init__(self) -> None:
        if not 0 < self.min_period_s <= self.max_period_s:
            raise ValueError(f"need 0 < min_period_s <= max_period_s: {self}")


@runtime_checkable
class FrameSignal(Protocol):
    """A source that can say when a frame is ready (the streaming sources)."""

    def wait_frame(self, timeout_s: float) -> float | None:
        """Wait up to `timeout_s` for a frame the next `poll` returns; its ready time or None."""


def arrival_due_s(
    last_due_s: float,
    frame_s: float | None,
    had_frame: bool,
    period_s: float,
    cfg: TickCfg,
    not_before_s: float | None = None,
) -> float:
    """When the next step is due (arrival ticks).

    Args:
        last_due_s: When the previous step was due.
        frame_s: When the first frame not yet stepped on became ready (None: none so far).
        had_frame: The previous step's poll brought a new frame.
        period_s: The control period.
        cfg: The bounds.
        not_before_s: The end of the previous step if it overran (None otherwise).

    Returns:
        The due time: `frame_s` clamped to `last_due_s` + [min_period_s, wait], where wait is
        max_period_s after a step with a frame and the control period after one without; with
        no frame, `last_due_s` + wait; never before `not_before_s`.
    """
    latest = last_due_s + (cfg.max_period_s if had_frame else period_s)
    due = latest if frame_s is None else min(max(frame_s, last_due_s + cfg.min_period_s), latest)
    return due if not_before_s is None else max(due, not_before_s)


def wait_until_due(
    source: FrameSignal,
    last_due_s: float,
    had_frame: bool,
    period_s: float,
    cfg: TickCfg,
    not_before_s: float | None = None,
) -> float:
    """Block until the next step is due (`arrival_due_s`); returns its due time.

    Waits on the source's frame signal until a frame is ready or the latest due time passes,
    then, if the frame came early, sleeps out the minimum period. `time.perf_counter` clock.
    """
    frame_s = None
    while True:
        due = arrival_due_s(last_due_s, frame_s, had_frame, period_s, cfg, not_before_s)
        left = due - time.perf_counter()
        if left <= 0:
            return due
        if frame_s is None:
            frame_s = source.wait_frame(left)
        else:
            time.sleep(left)


__all__ = ["FrameSignal", "TickCfg", "TickMode", "arrival_due_s", "wait_until_due"]
