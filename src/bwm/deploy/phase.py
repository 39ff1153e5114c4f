"""Phase lock of the control tick to a streamed command: the tick comes shortly after a frame.

A 50 Hz loop polling a 50 Hz stream at an arbitrary phase makes each frame wait 0-20 ms
(uniformly) for the next tick before anything uses it. The loop keeps its 20 ms period but
slews the tick's phase so that it falls a margin after a frame becomes ready (`margin_s`, plus
`margin_per_jitter` times the stream's measured jitter): per tick, the
phase error is measured from the newest frame the poll returned, wrapped into half a period
either way (a frame that came just after the last tick is best caught by waiting a little
longer for the next one, not by hurrying through almost a whole period), and a fraction
`gain` of it is taken off the next period, at most `max_slew_s`. Periods therefore stay within
control period +- `max_slew_s` (15 to 25 ms at the defaults), and on average equal the
stream's.

The clock free-runs (every period exactly the control period) when the poll brought no frame,
before `min_intervals` regular frame intervals have been seen, and while the stream is jittery:
the running mean of |interval - period| over frames (each term capped at one period) is above
`max_jitter_s`. A gap of more than `max_gap_periods` periods (a stalled or restarted stream)
starts the estimate again. Pure functions of the previous state and the poll's times: no
clock is read here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True, kw_only=True)
class PhaseLockCfg:
    """How the control tick follows the command stream's phase."""

    enabled: bool = True
    """Slew the tick towards the stream (False: the tick free-runs at the control rate)."""
    margin_s: float = 0.002
    """Where the tick aims: this long after the newest frame became ready (the hand-over
    from the stream process and the loop's own wake-up take well under a millisecond)."""
    margin_per_jitter: float = 0.0
    """The aim moves later by this many times the stream's measured jitter (below): frames
    readied at varying times (a retargeter's IK) then still land before their tick instead
    of just after it, which costs them a whole period. Off by default: measured at 4.0, it
    cut the p99 of human frames in one of two runs, and the abuse benchmark was not yet
    shown to overrun no more with it (docs/retargeting.md)."""
    gain: float = 0.5
    """Fraction of the phase error corrected per tick (1: all at once, jitter included)."""
    max_slew_s: float = 0.005
    """Largest change of one period from the control period."""
    max_jitter_s: float = 0.004
    """Mean |frame interval - period| above which the stream is too irregular to lock to."""
    jitter_weight: float = 0.1
    """Weight of the newest interval in that running mean (about the last 10 frames)."""
    min_intervals: int = 5
    """Frame intervals seen before the lock engages."""
    max_gap_periods: float = 3.0
    """A frame interval longer than this many periods restarts the jitter estimate."""

    def __post_init__(self) -> None:
        if not (0 < self.gain <= 1 and 0 < self.jitter_weight <= 1):
            raise ValueError("gain and jitter_weight must be in (0, 1]")
        bounds = (self.margin_s, self.margin_per_jitter, self.max_slew_s, self.max_jitter_s)
        if min(bounds) < 0 or self.min_intervals < 1:
            raise ValueError("margin, slew and jitter bounds must be >= 0, min_intervals >= 1")
        if self.max_gap_periods <= 1:
            raise ValueError("max_gap_periods must exceed one period")


class PhaseState(NamedTuple):
    """What the lock remembers between ticks."""

    last_ready_s: float | None = None
    """When the newest frame seen so far became ready (None: none yet)."""
    jitter_s: float = 0.0
    """Running mean of |frame interval - period|."""
    intervals: int = 0
    """Frame intervals in that mean since the last restart."""


def track_jitter(
    state: PhaseState, ready_s: Sequence[float], period_s: float, cfg: PhaseLockCfg
) -> PhaseState:
    """Fold the ready times of newly polled frames (oldest first) into the jitter estimate."""
    last, jitter, n = state
    for t in ready_s:
        if last is not None:
            interval = t - last
            if interval > cfg.max_gap_periods * period_s:
                jitter, n = 0.0, 0
            else:
                dev = min(abs(interval - period_s), period_s)
                jitter = dev if n == 0 else jitter + cfg.jitter_weight * (dev - jitter)
                n += 1
        last = t
    return PhaseState(last, jitter, n)


def phase_error_s(lag_s: float, period_s: float, margin_s: float) -> float:
    """How late this tick is against the stream (positive: it should have come earlier).

    `lag_s` (time since the newest frame became ready) minus `margin_s`, wrapped to
    [-period / 2, period / 2): frames come once a period, so a tick almost a period late is
    nearly on time for the next frame.
    """
    return (lag_s - margin_s + 0.5 * period_s) % period_s - 0.5 * period_s


def next_period(
    state: PhaseState,
    ready_s: Sequence[float],
    poll_s: float,
    period_s: float,
    cfg: PhaseLockCfg,
) -> tuple[float, PhaseState]:
    """The time to the next tick, and the new state.

    Args:
        state: The lock's state after the previous tick.
        ready_s: When each frame this tick's poll returned became ready, oldest first (same
            clock as `poll_s`; empty: no frame, or a source that does not time its frames).
        poll_s: When the poll happened.
        period_s: The control period.
        cfg: The lock's settings.

    Returns:
        (period in seconds, within period_s +- cfg.max_slew_s; state for the next call).
    """
    state = track_jitter(state, ready_s, period_s, cfg)
    locked = cfg.enabled and len(ready_s) > 0 and state.intervals >= cfg.min_intervals
    if not locked or state.jitter_s > cfg.max_jitter_s:
        return period_s, state
    margin_s = cfg.margin_s + cfg.margin_per_jitter * state.jitter_s
    error = phase_error_s(poll_s - ready_s[-1], period_s, margin_s)
    slew = min(max(cfg.gain * error, -cfg.max_slew_s), cfg.max_slew_s)
    return period_s - slew, state
