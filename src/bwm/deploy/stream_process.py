"""The command stream served from a process of its own: the loop sees only validated frames.

`ProcessSource` runs a `WebSocketSource` (or `HumanSource`) in a worker process
(`bwm.deploy.worker`): receiving, JSON parsing, the guard's token, size and rate checks,
validation, `seq` ordering and, for human frames, retargeting all happen there. The thread
that queued a valid message drains the source and sends one `Batch`, of at most
`max_frames_per_batch` frames (the newest: older ones are counted as "overflow"), through a
channel of at most `max_batches` batches, when a slot is free; otherwise a forwarding thread
does it (it also wakes every `flush_s` to pass on the drop counters). When the loop falls
behind, the channel is full, the forwarder waits, and meanwhile frames pile up in the source's
own bounded queue, so the next batch carries the newest frames: latest frames win, which is
what a teleoperation stream wants (an old pose is worth nothing once a newer one is there).

The loop's `poll` takes at most `max_batches` batches with non-blocking reads: its work per
tick is bounded whatever arrives on the socket, and a flood of garbage costs the loop's
interpreter nothing (it is parsed, rate limited and counted in the other process's). Between
steps, arrival ticks (`bwm.deploy.tick`) call `wait_frame`, which sleeps on the queue's pipe
until a batch comes and keeps it for the next `poll`; batches without frames (counters,
controls) are merged and the wait goes on, so only a frame ends it early.
Counters are copies, sent with each batch: `stats` is at most `flush_s` behind, and exact
after `close()`.
"""

from __future__ import annotations

import collections
import functools
import queue
import threading
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from bwm.deploy.cores import available_cores, pin_process
from bwm.deploy.guard import check_bind
from bwm.deploy.sources import Frame, Poll, SourceStats, WebSocketSource
from bwm.deploy.worker import Worker


class Batch(NamedTuple):
    """What the stream process sends the loop in one go (plain values: cheap to unpickle)."""

    frames: bytes
    """Valid frames, oldest first: float64 rows of root position (3), root quaternion (4),
    joint angles (J), then the (arrived, ready) perf_counter seconds (one clock for all
    processes)."""
    switch: bool
    """A behaviour switch came."""
    r_safe: float | None
    """The newest requested R_safe, if any."""
    stats: tuple[int, int, tuple[tuple[str, int], ...]] | None
    """(accepted, connections, rejected by reason) when they changed since the last batch."""
    human_w: np.ndarray | None
    """Scaled keypoints of the newest human frame (human sources only)."""


def _pack(frames: list[Frame], times_s: list[tuple[float, float]]) -> bytes:
    rows = [np.concatenate([*f, t]) for f, t in zip(frames, times_s, strict=True)]
    return np.stack(rows).tobytes() if rows else b""


def _unpack(data: bytes, num_joints: int) -> tuple[list[Frame], list[tuple[float, float]]]:
    if not data:
        return [], []
    rows = np.frombuffer(data, dtype=np.float64).reshape(-1, 7 + num_joints + 2)
    frames = [Frame(r[:3], r[3:7], r[7:-2]) for r in rows]
    return frames, [(float(r[-2]), float(r[-1])) for r in rows]


def _stats(packed: tuple[int, int, tuple[tuple[str, int], ...]]) -> SourceStats:
    accepted, connections, rejected = packed
    return SourceStats(accepted, collections.Counter(dict(rejected)), connections)


def websocket_source(num_joints: int, **kw) -> Callable[[], WebSocketSource]:
    """A picklable recipe for `WebSocketSource(num_joints, **kw)` (built in the worker)."""
    check_bind(kw.get("host", "127.0.0.1"), kw.get("token"))  # here, before spawning
    return functools.partial(WebSocketSource, num_joints, **kw)


def human_source(robot_name: str, **kw) -> Callable[[], WebSocketSource]:
    """A picklable recipe for `HumanSource(get_robot(robot_name), **kw)`."""
    check_bind(kw.get("host", "127.0.0.1"), kw.get("token"))
    return functools.partial(_build_human, robot_name, **kw)


def _build_human(robot_name: str, **kw) -> WebSocketSource:
    from bwm.deploy.human_source import HumanSource
    from bwm.robots import get_robot

    return HumanSource(get_robot(robot_name), **kw)


class ProcessSource:
    """A `CommandSource` whose server runs in a worker process (module docstring)."""

    can_see_ahead = False

    def __init__(
        self,
        build: Callable[[], WebSocketSource],
        *,
        max_batches: int = 4,
        max_frames_per_batch: int = 32,
        flush_s: float = 0.05,
        cpus: frozenset[int] | None = None,
    ) -> None:
        """Start the stream process; returns once it listens (see `.port`).

        Args:
            build: A picklable recipe (`websocket_source`, `human_source`).
            max_batches: Batches in flight to the loop at most, and taken per `poll` at most.
            max_frames_per_batch: Newest frames a batch carries at most (the loop jumps a
                stream more than look-ahead + 10 frames ahead forward anyway).
            flush_s: Longest time between two batches while counters change.
            cpus: Cores the stream process and all its threads run on (None: those of the
                parent); with the loop pinned to a core, the others (`bwm.deploy.cores`).

        Raises:
            OSError: The address cannot be bound (port in use).
            ValueError: Bad batch limits, or `cpus` empty or not all available.
        """
        if min(max_batches, max_frames_per_batch) < 1 or flush_s <= 0:
            raise ValueError("batch limits must be >= 1 and flush_s > 0")
        if cpus is not None and not (cpus and frozenset(cpus) <= available_cores()):
            raise ValueError(f"cpus must be some of {sorted(available_cores())}, not {cpus}")
        self.max_batches = max_batches
        self._worker = Worker(
            _serve,
            (build, max_frames_per_batch, flush_s, cpus),
            inbox_size=1,
            outbox_size=max_batches,
        )
        info = self._worker.info
        self.host, self.port, self.num_joints = info["host"], info["port"], info["num_joints"]
        self.stats = SourceStats()
        self.polled_arrivals: list[tuple[float, float, float]] = []
        """(arrived, ready, polled) perf_counter times of the frames the last `poll` returned."""
        self._held, self._held_batches = Poll(), 0  # what `wait_frame` took, for `poll`
        if info["human"]:
            self.latest_human_w: np.ndarray | None = None
            """Scaled keypoints of the newest human frame, (K, 3) (for the viewer)."""

    @property
    def url(self) -> str:
        """ws://host:port of the server."""
        return f"ws://{self.host}:{self.port}"

    @property
    def alive(self) -> bool:
        """The stream process is running (False after a crash, or after `close`)."""
        return self._worker.alive

    def wait_frame(self, timeout_s: float) -> float | None:
        """Wait up to `timeout_s` for a frame that the next `poll` returns (arrival ticks).

        Batches that come meanwhile are kept for that `poll` (merged: one without a frame
        carries only counters or controls, and the wait goes on).

        Returns:
            When the oldest such frame joined the stream process's queue
            (`time.perf_counter`, one clock for all processes), or None if none came in time.
        """
        deadline = time.perf_counter() + timeout_s
        while not self._held.frames:
            left = deadline - time.perf_counter()
            if left <= 0:
                return None
            try:
                batch = self._worker.get(left)
            except queue.Empty:
                return None
            if batch is not None:
                self._merge(self._held, batch)
                self._held_batches += 1
        return self._held.times_s[0][1]

    def poll(self) -> Poll:
        """What `wait_frame` kept, then batches up to `max_batches` in all, merged; never blocks."""
        out, self._held = self._held, Poll()
        taken, self._held_batches = self._held_batches, 0
        for _ in range(max(0, self.max_batches - taken)):
            try:
                batch = self._worker.get_nowait()
            except queue.Empty:
                break
            if batch is not None:
                self._merge(out, batch)
        now = time.perf_counter()
        self.polled_arrivals = [(a, r, now) for a, r in out.times_s]
        return out

    def _merge(self, out: Poll, batch: Batch) -> None:
        frames, times = _unpack(batch.frames, self.num_joints)
        out.frames += frames
        out.times_s += times
        out.switch = out.switch or batch.switch
        if batch.r_safe is not None:
            out.r_safe = batch.r_safe
        if batch.stats is not None:
            self.stats = _stats(batch.stats)
        if batch.human_w is not None:
            self.latest_human_w = batch.human_w

    def close(self) -> None:
        """Stop the server and its process; `stats` then holds the final counts."""
        for batch in self._worker.close():
            if isinstance(batch, Batch) and batch.stats is not None:
                self.stats = _stats(batch.stats)


def _serve(build, max_frames: int, flush_s: float, cpus, *, inbox, outbox, ready) -> None:
    """The stream process: serve until the parent sends None, forwarding batches."""
    from threadpoolctl import threadpool_limits

    if cpus is not None:  # first: every thread started below inherits it
        pin_process(cpus)
    source = build()
    # After the build, which loads the IK's BLAS libraries: on small matrices more threads only
    # add jitter, and idle OpenBLAS threads spin, taking a core from the loop after each frame.
    threadpool_limits(1)
    human = hasattr(source, "latest_human_w")
    # `ready` first: the parent takes the outbox's first message as the ready one, and the
    # forwarder's first batch (its counters are always new) would otherwise race it there.
    ready(
        {"host": source.host, "port": source.port, "num_joints": source.num_joints, "human": human}
    )
    stop = threading.Event()
    forward = _Forwarder(source, outbox, max_frames)
    source.on_queued = forward.now
    forwarder = threading.Thread(target=forward.run, args=(stop, flush_s), daemon=True)
    forwarder.start()
    while inbox.get() is not None:
        pass
    source.on_queued = None
    source.close()
    stop.set()
    source.arrived.set()
    forwarder.join()
    with forward.lock:  # after any send a receiving thread still had under way
        outbox.put(_batch(source, max_frames, None))  # what is left
        outbox.put(_batch(source, max_frames, None))  # the final counts, that drain included


class _Forwarder:
    """Sends what the source queued to the loop as batches, from the receiving thread when it can.

    `now` runs in the thread that just queued a message (after a human frame's IK): it sends at
    once if the outbox has a free slot and no other send is under way, so a frame reaches the
    loop without waking another thread. Otherwise (the loop is behind, or a send is going on)
    it returns at once and the source sets `arrived`, which wakes `run`, the forwarding
    thread, to send it, waiting for a slot while the loop is behind (latest frames win, see
    the module docstring); `run` also wakes every `flush_s` to pass on the counters. One lock
    orders the sends, so batches leave in the order they were drained.
    """

    def __init__(self, source, outbox, max_frames: int) -> None:
        self.source, self.outbox, self.max_frames = source, outbox, max_frames
        self.lock = threading.Lock()
        """Held by whoever drains and sends."""
        self._last = None  # the counters sent last

    def _make(self) -> Batch | None:
        batch = _batch(self.source, self.max_frames, self._last)
        if batch.frames or batch.switch or batch.r_safe is not None or batch.stats is not None:
            self._last = batch.stats or self._last
            return batch
        return None

    def now(self) -> bool:
        """Send what is queued if that needs no waiting (the receiving thread's call).

        Returns:
            True if it was sent (or there was nothing to send), False if it is left for `run`.
        """
        if not self.lock.acquire(blocking=False):
            return False
        try:
            return self.outbox.offer(self._make)
        finally:
            self.lock.release()

    def run(self, stop: threading.Event, flush_s: float) -> None:
        """The forwarding thread: send what `now` could not, and the counters' changes."""
        while not stop.is_set():
            self.source.arrived.wait(flush_s)
            self.source.arrived.clear()  # before draining: a message queued later sets it again
            with self.lock:
                batch = self._make()
                if batch is not None:
                    self.outbox.put(batch)  # waits while the loop is behind


def _batch(source, max_frames: int, last) -> Batch:
    """Drain `source`; counters only when they differ from `last` (the ones sent before).

    The counters are read before the drain, so they never count a frame that is not in this
    batch or an earlier one (read after it, a frame arriving in between would be counted here
    and sent only in the next batch); what they miss goes with the next batch.
    """
    s = source.stats_copy()
    poll = source.poll()
    extra = len(poll.frames) - max_frames
    if extra > 0:
        source.drop("overflow", extra)
    frames = _pack(poll.frames[-max_frames:], poll.times_s[-max_frames:])
    stats = (s.accepted, s.connections, tuple(sorted(s.rejected.items())))
    human = getattr(source, "latest_human_w", None) if frames else None
    return Batch(frames, poll.switch, poll.r_safe, None if stats == last else stats, human)
