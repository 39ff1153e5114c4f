"""The real-time control loop: a command source drives the deployed step against MuJoCo at 50 Hz.

One step, in the strict order of paper 3.4: read the command source, build c_t and s_t, run
`bwm.controller.Controller.step` (E, filter against G_{t-1}, Transformer and heads), turn the
action into PD targets, step 200 Hz physics four times. Every stage is timed; a step that ends
too late (after the next tick of a clock, or a control period after it was due with arrival
ticks) is an overrun, and the loop goes on from there instead of bursting to catch up. It
sleeps to hold the rate, it never free-runs (unless `Pacing.FREE_RUN` is asked for, for
offline recording). Against a stream (`LoopCfg.tick`, `bwm.deploy.tick`),
by default it steps when a new frame is ready, no sooner than 15 ms and no later than 30 ms
after the previous step (20 ms without a stream), so a frame waits for the step that uses it
only for the hand-over instead of 0-20 ms; the other choices are a 20 ms clock whose phase
is slewed towards the stream's (`bwm.deploy.phase`) and the fixed 20 ms clock, which file
replay always uses.

Modes (`LoopMode`): IDLE until the first look-ahead's worth of frames has arrived; RUNNING the
policy; HOLD, a passive PD hold of the default stand when the stream stops for
`hold_timeout_s`, left once a fresh look-ahead has arrived; STOPPED at the end of a file, at
`stop()` or after `max_duration_s`. Entering and leaving HOLD is a hand-off to and from direct PD
control, so G_{t-1} is discarded both times (paper 3.4); a behaviour-switch message discards it
too. R_safe requested from any thread (CLI console, viewer, network message) is applied at the
start of the next step.
"""

from __future__ import annotations

import enum
import gc
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch

from bwm.controller import Controller, InvalidateReason
from bwm.deploy.phase import PhaseLockCfg, PhaseState, next_period
from bwm.deploy.plant import Plant
from bwm.deploy.sources import CommandSource
from bwm.deploy.standing import StandingCfg, StandingReference, fallen
from bwm.deploy.tick import FrameSignal, TickCfg, TickMode, wait_until_due
from bwm.deploy.timing import STAGES, LoopReport, StageClock, StepLog, timing_table
from bwm.deploy.window import FrameBuffer, WindowBuilder, WindowCfg


class LoopMode(enum.IntEnum):
    """State of the loop."""

    IDLE = 0
    """Waiting for the first look-ahead of frames; PD stand."""
    RUNNING = 1
    """The policy drives the robot."""
    HOLD = 2
    """The stream stopped: passive PD hold of the default stand."""
    STOPPED = 3
    """Finished; `run` returns."""


class Pacing(enum.Enum):
    """How the loop spaces its steps."""

    REALTIME = "realtime"
    """Sleep to one step per control period (deployment, `bwm play`, `bwm serve`)."""
    FREE_RUN = "free_run"
    """As fast as possible, with time counted in control periods (offline recording, tests)."""


@dataclass(frozen=True, kw_only=True)
class LoopCfg:
    """Settings of the live loop."""

    control_hz: float = 50.0  # paper 3.1
    """Control rate."""
    window: WindowCfg = field(default_factory=WindowCfg)
    """Reference window, look-ahead and frame buffer."""
    hold_timeout_s: float = 0.25
    """No new frame for this long while running: switch to the PD hold."""
    warmup_steps: int = 50
    """Steps left out of the deadline and timing statistics (first calls allocate)."""
    max_duration_s: float | None = None
    """Stop after this much loop time (None: until the source ends or `stop()`)."""
    pacing: Pacing = Pacing.REALTIME
    """Real-time sleeping or free running."""
    log_capacity: int = 1 << 16
    """Steps kept in the per-step log (21 min at 50 Hz)."""
    resync_slack_frames: int = 10
    """A stream running ahead by more than look-ahead + this is jumped forward."""
    tick: TickCfg = field(default_factory=TickCfg)
    """When the loop steps against a streamed command (`bwm.deploy.tick`): on a new frame's
    arrival (the default), on the phase-locked clock or on the fixed clock."""
    phase_lock: PhaseLockCfg = field(default_factory=PhaseLockCfg)
    """Slewing of the tick's phase towards a streamed command's (`bwm.deploy.phase`), with
    `tick.mode` phase."""
    min_lead_frames: int = 5
    """The reference waits (repeats its frame) rather than come closer than this to the newest
    frame (capped at the look-ahead): after a stall shorter than the hold timeout at most
    window - this many frames stay extrapolated, instead of the whole window."""
    wait: str = "pd"
    """What holds the robot while no frames drive it (IDLE, HOLD): "pd", the default stand on
    direct PD; "policy", the policy tracking a standing reference (`bwm.deploy.standing`)."""
    standing: StandingCfg = field(default_factory=StandingCfg)
    """With `wait` "policy": the standing reference and the fall criterion."""

    def __post_init__(self) -> None:
        if not (self.control_hz > 0 and self.hold_timeout_s > 0 and self.warmup_steps >= 0):
            raise ValueError(f"bad loop config: {self}")
        if self.resync_slack_frames < 0 or self.min_lead_frames < 0:
            raise ValueError(f"bad loop config: {self}")
        if self.wait not in ("pd", "policy"):
            raise ValueError(f"wait must be 'pd' or 'policy', not {self.wait!r}")
        if not self.tick.min_period_s <= self.period_s <= self.tick.max_period_s:
            raise ValueError(f"the control period must lie within the tick's bounds: {self}")

    @property
    def period_s(self) -> float:
        """Control period."""
        return 1.0 / self.control_hz


class Snapshot(NamedTuple):
    """The latest step, for viewers and recorders (a fresh object per step)."""

    step: int
    mode: LoopMode
    time_s: float
    robot_qpos: np.ndarray
    """(nq,)."""
    ref_qpos: np.ndarray | None
    """The current reference frame as a qpos (nq,); None before any frame arrived."""
    fired: bool
    m2: float
    r_safe: float
    stage_ms: np.ndarray
    """(len(STAGES),)."""
    overruns: int
    rejected: int


class LiveLoop:
    """Drives a `Controller` from a `CommandSource` against a `Plant` (module docstring)."""

    def __init__(
        self,
        controller: Controller,
        source: CommandSource,
        plant: Plant,
        cfg: LoopCfg | None = None,
        observers: list[Callable[[Snapshot], None]] | None = None,
    ) -> None:
        """Allocate buffers; the robot stays where the plant put it until `run`."""
        self.cfg = cfg or LoopCfg()
        self.controller, self.source, self.plant = controller, source, plant
        nj = plant.robot.num_joints
        self.buffer = FrameBuffer(self.cfg.window.buffer_frames, nj)
        self.builder = WindowBuilder(self.cfg.window, nj)
        self.log = StepLog(self.cfg.log_capacity)
        # A compiled step is one graph: hooks inside it would recompile it (and could not time
        # its parts), so its whole time is reported under `transformer`.
        compiled = getattr(controller, "compiled", False)
        self.clock = None if compiled else StageClock(controller.model)
        self.observers = list(observers or [])
        self.mode = LoopMode.IDLE
        self.latest: Snapshot | None = None
        self.current = -1
        self.fresh = 0
        self.hold_events = self.switches = self.overruns = self.skipped_ticks = 0
        self.stop_reason = ""
        self._zero_action = torch.zeros(1, nj)
        self._stand = plant.pd_targets(self._zero_action)
        self._a_prev: torch.Tensor | None = None
        self._ended = False
        self._last_frame_s = 0.0
        self._pending_r_safe: float | None = None
        self._phase = PhaseState()
        self._ready_s: list[float] = []
        self._poll_s = 0.0
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._signal = source if isinstance(source, FrameSignal) else None
        modes = {TickMode.PHASE} if self._signal is not None else set()
        if self._signal is not None and self.cfg.pacing is Pacing.REALTIME:
            modes.add(TickMode.ARRIVAL)
        self.tick_mode = self.cfg.tick.mode if self.cfg.tick.mode in modes else TickMode.CLOCK
        self.standing = None
        if self.cfg.wait == "policy":
            frames = self.cfg.window.window_frames
            self.standing = StandingReference(plant.robot, self.cfg.standing, self.cfg.period_s,
                                              frames)  # fmt: skip
        self.falls = 0
        self._fallen = False
        """The tick used: a source that does not stream (file replay) runs on the fixed clock,
        and arrival ticks need real time (free running has nothing to wait for)."""

    # Control from other threads ----------------------------------------------------------
    def request_r_safe(self, value: float) -> None:
        """Ask for a new safety radius; it applies at the start of the next step."""
        if math.isnan(value) or value < 0:
            raise ValueError(f"R_safe must be >= 0 (inf allowed), got {value}")
        self._pending_r_safe = float(value)

    def stop(self, reason: str = "stop requested") -> None:
        """Make `run` return after the current step."""
        self.stop_reason = self.stop_reason or reason
        self._stop.set()

    # One step ----------------------------------------------------------------------------
    def now_s(self) -> float:
        """Loop time: wall clock in real time, control periods counted when free running."""
        if self.cfg.pacing is Pacing.FREE_RUN:
            return self.log.count * self.cfg.period_s
        return time.perf_counter() - self._t0

    def _read_command(self, now: float) -> None:
        poll = self.source.poll()
        self._poll_s = time.perf_counter()
        self._ready_s = [ready for _, ready in poll.times_s]
        for frame in poll.frames:
            self.buffer.push(frame)
        if poll.frames:
            self._last_frame_s = now
            self.fresh += len(poll.frames)
        self._ended = self._ended or poll.ended
        if poll.r_safe is not None:
            self._pending_r_safe = poll.r_safe
        if self._pending_r_safe is not None:
            self.controller.r_safe, self._pending_r_safe = self._pending_r_safe, None
        if poll.switch and self.mode is LoopMode.RUNNING:
            self.controller.invalidate(
                torch.ones(1, dtype=torch.bool), InvalidateReason.BEHAVIOUR_SWITCH
            )
            self.switches += 1

    def _enough_fresh(self) -> bool:
        return self.fresh > self.cfg.window.lookahead_frames or (self._ended and self.fresh > 0)

    def _update_mode(self, now: float) -> None:
        lookahead = self.cfg.window.lookahead_frames
        if self.mode in (LoopMode.IDLE, LoopMode.HOLD) and self._enough_fresh():
            if self.mode is LoopMode.HOLD or self.standing is not None:
                self._handoff()
            self.mode = LoopMode.RUNNING
            self.current = max(self.buffer.newest - lookahead, self.buffer.newest - self.fresh + 1)
            return
        if self.mode is not LoopMode.RUNNING:
            return
        lead = self.buffer.newest - self.current
        if self._ended or lead > min(self.cfg.min_lead_frames, lookahead):
            self.current += 1
        if self._ended and self.current >= self.buffer.newest:
            self.mode = LoopMode.STOPPED
            self.stop_reason = self.stop_reason or "end of the command stream"
        elif not self._ended and now - self._last_frame_s > self.cfg.hold_timeout_s:
            self.mode, self.fresh = LoopMode.HOLD, 0
            self.hold_events += 1
            self._handoff()
        elif self.buffer.newest - self.current > lookahead + self.cfg.resync_slack_frames:
            self.current = self.buffer.newest - lookahead

    def _handoff(self) -> None:
        """To or from direct PD control (or the standing reference): G_{t-1} is discarded."""
        everyone = torch.ones(1, dtype=torch.bool)
        if self.standing is not None:  # the policy kept control: only its reference switched
            self.standing.stop()
            self.controller.invalidate(everyone, InvalidateReason.BEHAVIOUR_SWITCH)
            return
        self.controller.invalidate(everyone, InvalidateReason.PD_HANDOFF)
        # The PD hold applied the default pose, i.e. action zero: that is a_{t-1} on resuming.
        self._a_prev = self._zero_action

    def step(self) -> int:
        """One control step (no sleeping); returns its row in `log`."""
        row, log = self.log.row(), self.log
        t = [time.perf_counter()]
        now = self.now_s()
        self._read_command(now)
        self._update_mode(now)
        t.append(time.perf_counter())
        result = None
        standing = self.standing is not None and self.mode in (LoopMode.IDLE, LoopMode.HOLD)
        if self.mode is LoopMode.RUNNING or standing:
            root_pos, root_mat, state = self.plant.observe()
            if standing:
                window = self._standing_window(root_pos, root_mat)
            else:
                window = self.builder.build(self.buffer, self.current, root_pos, root_mat)
            t.append(time.perf_counter())
            result = self.controller.step(window, state, a_prev=self._a_prev)
            self._a_prev = None
            end = time.perf_counter()
            marks = (t[-1], t[-1]) if self.clock is None else self.clock.marks()
            t += [*marks, end]
            targets = self.plant.pd_targets(result.action)
        else:
            t += [t[-1]] * 4
            targets = self._stand
        t.append(time.perf_counter())
        if self.mode is not LoopMode.STOPPED:
            self.plant.step(targets)
        t.append(time.perf_counter())
        log.record_stages(row, t)
        self._log_step(row, result)
        return row

    def _standing_window(self, root_pos: torch.Tensor, root_mat: torch.Tensor) -> torch.Tensor:
        """c_t of the standing reference, restarted from the robot's pose when a wait begins."""
        assert self.standing is not None
        if not self.standing.started:
            qpos = self.plant.qpos
            joints = qpos[self.plant.scene.joint_qpos_adr]
            self.standing.restart(qpos[0:3], qpos[3:7], joints)
        return self.standing.window(self.builder, root_pos, root_mat)

    def _log_step(self, row: int, result) -> None:
        log = self.log
        log.mode[row] = self.mode
        log.ref_index[row] = self.current
        r = self.controller.r_safe
        log.r_safe[row] = float(r) if not isinstance(r, torch.Tensor) else float(r[0])
        if result is not None:
            log.fired[row] = bool(result.fired[0])
            log.passed_through[row] = bool(result.passed_through[0])
            log.m2[row] = float(result.m2[0])
        else:
            log.fired[row] = log.passed_through[row] = False
            log.m2[row] = 0.0
        self._publish(row)

    def _publish(self, row: int) -> None:
        if self.standing is not None:  # falls are counted where the robot can be kept up
            down = fallen(self.plant.qpos, self.cfg.standing)
            self.falls += down and not self._fallen
            self._fallen = down
        ref = None
        if self.buffer.count:
            f = self.builder.frame(self.buffer, max(self.current, 0))
            ref = self.plant.qpos_of(*f)
        log = self.log
        self.latest = Snapshot(
            step=log.count - 1,
            mode=self.mode,
            time_s=self.now_s(),
            robot_qpos=self.plant.qpos,
            ref_qpos=ref,
            fired=bool(log.fired[row]),
            m2=float(log.m2[row]),
            r_safe=float(log.r_safe[row]),
            stage_ms=log.stage_s[row] * 1e3,
            overruns=self.overruns,
            rejected=self.source.stats.num_rejected,
        )
        for observer in self.observers:
            observer(self.latest)

    # The paced loop ----------------------------------------------------------------------
    def run(self) -> LoopReport:
        """Step until STOPPED, `stop()` or `max_duration_s`; returns the report."""
        period, cfg = self.cfg.period_s, self.cfg
        # The cyclic garbage collector can pause for milliseconds at any allocation; the loop
        # allocates little per step, so it runs with collection off and collects once at exit.
        gc.collect()
        gc.freeze()
        gc_was_enabled = gc.isenabled()
        gc.disable()
        # A stream thread busy with a flood holds the interpreter lock for up to the switch
        # interval (5 ms by default) before the loop thread gets it back; 1 ms bounds that wait.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(switch_interval, 0.001))
        try:
            return self._run(period, cfg)
        finally:
            sys.setswitchinterval(switch_interval)
            if gc_was_enabled:
                gc.enable()
            gc.unfreeze()

    def _run(self, period: float, cfg: LoopCfg) -> LoopReport:
        self._t0 = time.perf_counter()
        tick = self._t0
        while self.mode is not LoopMode.STOPPED and not self._stop.is_set():
            if cfg.max_duration_s is not None and self.now_s() >= cfg.max_duration_s:
                self.stop_reason = self.stop_reason or "max duration"
                break
            start = time.perf_counter()
            row = self.step()
            end = time.perf_counter()
            self.log.compute_s[row] = end - start
            self.log.wake_late_s[row] = max(0.0, start - tick)
            if self.tick_mode is TickMode.ARRIVAL:
                tick = self._arrival_tick(row, tick, end, period)
            else:
                tick = self._clock_tick(row, tick, end, period)
        if self.mode is not LoopMode.STOPPED:
            self.mode = LoopMode.STOPPED
        return self.report(time.perf_counter() - self._t0)

    def _count_overrun(self, row: int, late: bool) -> None:
        self.log.overrun[row] = late
        if late and self.log.count > self.cfg.warmup_steps:
            self.overruns += 1

    def _clock_tick(self, row: int, tick: float, end: float, period: float) -> float:
        """The fixed or phase-locked clock: sleep to the next tick; returns its time.

        An overrun is a step that ends after the next tick; the ticks it missed are skipped.
        """
        next_s = period
        if self.tick_mode is TickMode.PHASE:
            next_s, self._phase = next_period(
                self._phase, self._ready_s, self._poll_s, period, self.cfg.phase_lock
            )
        self.log.period_s[row] = next_s
        late = self.cfg.pacing is Pacing.REALTIME and end > tick + next_s
        self._count_overrun(row, late)
        tick += next_s
        if self.cfg.pacing is Pacing.REALTIME:
            if late:
                skip = math.floor((end - tick) / period + 1.0)
                tick += period * skip
                self.skipped_ticks += skip
            time.sleep(max(0.0, tick - time.perf_counter()))
        return tick

    def _arrival_tick(self, row: int, due: float, end: float, period: float) -> float:
        """Wait until the next step is due on a frame's arrival (`bwm.deploy.tick`).

        An overrun is a step that ends more than a control period after it was due (the next
        frame of a 50 Hz stream then waits for it); the next step is then due no sooner than
        its end. There is no grid of ticks to skip: the wait shows in the logged period.
        """
        late = end > due + period
        self._count_overrun(row, late)
        assert self._signal is not None  # arrival ticks only with a streaming source
        next_due = wait_until_due(
            self._signal, due, bool(self._ready_s), period, self.cfg.tick, end if late else None
        )
        self.log.period_s[row] = next_due - due
        return next_due

    def report(self, elapsed_s: float) -> LoopReport:
        """Summary of the steps so far (`elapsed_s`: wall time they took)."""
        skip = self.cfg.warmup_steps
        running = self.log.column("mode", skip) == LoopMode.RUNNING
        steps = self.log.count
        hz = steps / elapsed_s if self.cfg.pacing is Pacing.REALTIME and elapsed_s > 0 else 0.0
        return LoopReport(
            steps=steps,
            running_steps=int((self.log.column("mode") == LoopMode.RUNNING).sum()),
            overruns_after_warmup=self.overruns,
            skipped_ticks=self.skipped_ticks,
            achieved_hz=hz,
            hold_events=self.hold_events,
            switches=self.switches,
            rejected=dict(self.source.stats.rejected),
            stop_reason=self.stop_reason or "stopped",
            tick=self.tick_mode.value,
            timings=timing_table(self.log, skip, running),
        )

    def close(self) -> None:
        """Detach the timing hooks and close the source (the plant belongs to the caller)."""
        if self.clock is not None:
            self.clock.remove()
        self.source.close()


__all__ = ["STAGES", "LiveLoop", "LoopCfg", "LoopMode", "LoopReport", "Pacing", "Snapshot"]
