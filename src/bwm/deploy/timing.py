"""Per-stage timings, the per-step log of the live loop (arrays allocated up front), its report."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from bwm.model import BehaviorWorldModel

STAGES = (
    "read_command",
    "build_window",
    "encoder",
    "filter",
    "transformer",
    "pd",
    "physics",
)
"""Timed stages of one control step, in order. build_window includes s_t; transformer includes
the heads; physics is the decimation substeps of MuJoCo."""


class StageClock:
    """Timestamps inside `Controller.step` from module hooks, so the step is not re-implemented.

    The encoder's forward hook marks the end of E; the Transformer input projection's pre-hook
    marks the end of the filter (control_step calls it right after retracting z).
    """

    def __init__(self, model: BehaviorWorldModel) -> None:
        """Attach the hooks to `model.encoder` and `model.core.input`."""
        self.encoder_done = 0.0
        self.filter_done = 0.0
        self._handles = [
            model.encoder.register_forward_hook(self._mark_encoder),
            model.core.input.register_forward_pre_hook(self._mark_filter),
        ]

    def _mark_encoder(self, *_args) -> None:
        self.encoder_done = time.perf_counter()

    def _mark_filter(self, *_args) -> None:
        self.filter_done = time.perf_counter()

    def marks(self) -> tuple[float, float]:
        """(end of E, end of the filter) of the last step."""
        return self.encoder_done, self.filter_done

    def remove(self) -> None:
        """Detach the hooks."""
        for h in self._handles:
            h.remove()


class StepLog:
    """What every step did, in preallocated arrays of `capacity` rows (a ring when full)."""

    def __init__(self, capacity: int) -> None:
        """Allocate every column once."""
        self.capacity = capacity
        self.stage_s = np.zeros((capacity, len(STAGES)))
        self.target_s = np.zeros(capacity)
        """When the step's PD targets were ready (the end of `pd`, before `physics`),
        perf_counter seconds."""
        self.end_s = np.zeros(capacity)
        """When the step ended (after `physics`), perf_counter seconds."""
        self.compute_s = np.zeros(capacity)
        self.wake_late_s = np.zeros(capacity)
        """How long after it was due the step began."""
        self.period_s = np.zeros(capacity)
        """Time from when this step was due to when the next one was (the phase lock and
        arrival ticks vary it; with a clock, ticks skipped after an overrun are not in it)."""
        self.overrun = np.zeros(capacity, dtype=bool)
        """The step ended after the next tick (clocks), or more than a control period after it
        was due (arrival ticks, whose next tick is not known when the step ends)."""
        self.mode = np.zeros(capacity, dtype=np.int8)
        self.fired = np.zeros(capacity, dtype=bool)
        self.passed_through = np.zeros(capacity, dtype=bool)
        self.m2 = np.zeros(capacity)
        self.r_safe = np.zeros(capacity)
        self.ref_index = np.zeros(capacity, dtype=np.int64)
        self.count = 0

    def row(self) -> int:
        """The row of the step being logged now (call once per step, before writing)."""
        r = self.count % self.capacity
        self.count += 1
        return r

    def record_stages(self, row: int, marks_s: list[float]) -> None:
        """Log a step's stage times from its perf_counter marks: its start, then each stage's end.

        Args:
            row: The step's row (`row()`).
            marks_s: len(STAGES) + 1 times.
        """
        self.stage_s[row] = np.diff(marks_s)
        self.target_s[row] = marks_s[STAGES.index("physics")]
        self.end_s[row] = marks_s[-1]

    def last(self, n: int) -> slice | np.ndarray:
        """Row indices of the last `n` logged steps, oldest first."""
        n = min(n, self.count, self.capacity)
        if self.count <= self.capacity:
            return slice(self.count - n, self.count)
        return (np.arange(self.count - n, self.count)) % self.capacity

    def column(self, name: str, skip: int = 0) -> np.ndarray:
        """A column over every kept step after the first `skip` steps, oldest first."""
        return getattr(self, name)[self.last(max(0, self.count - skip))]


def percentiles_ms(samples_s: np.ndarray) -> tuple[float, float]:
    """(p50, p99) in milliseconds of a 1-D array of seconds (nan, nan when empty)."""
    if samples_s.size == 0:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(samples_s, [50, 99])
    return float(p50 * 1e3), float(p99 * 1e3)


def timing_table(log: StepLog, skip: int, running: np.ndarray | None = None) -> str:
    """A plain-text table of p50 / p99 per stage over steps after `skip` (policy steps only)."""
    stage = log.column("stage_s", skip)
    total = log.column("compute_s", skip)
    if running is not None:
        stage, total = stage[running], total[running]
    lines = [f"{'stage':<14}{'p50 ms':>9}{'p99 ms':>9}"]
    for i, name in enumerate(STAGES):
        p50, p99 = percentiles_ms(stage[:, i])
        lines.append(f"{name:<14}{p50:>9.3f}{p99:>9.3f}")
    p50, p99 = percentiles_ms(total)
    lines.append(f"{'step total':<14}{p50:>9.3f}{p99:>9.3f}")
    return "\n".join(lines)


@dataclass
class LoopReport:
    """Summary of a run."""

    steps: int
    running_steps: int
    overruns_after_warmup: int
    skipped_ticks: int
    """Ticks of the 50 Hz grid left out after overruns (steps + skipped = elapsed ticks); 0
    with arrival ticks, which have no grid (the wait after an overrun is in `period_s`)."""
    achieved_hz: float
    hold_events: int
    switches: int
    rejected: dict
    stop_reason: str
    timings: str
    tick: str = "clock"
    """The tick used (`bwm.deploy.tick.TickMode` value)."""

    def text(self) -> str:
        """Human-readable summary with the p50 / p99 timing table."""
        return (
            f"steps {self.steps} (policy {self.running_steps}) at {self.achieved_hz:.2f} Hz "
            f"({self.tick} tick), "
            f"overruns after warm-up {self.overruns_after_warmup} "
            f"(ticks skipped {self.skipped_ticks}), holds {self.hold_events}, "
            f"switches {self.switches}, rejected {self.rejected or 0}, "
            f"stopped: {self.stop_reason}\n{self.timings}"
        )
