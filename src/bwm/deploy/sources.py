"""Command sources: where the live loop's reference frames come from (paper 3.1).

One interface, `CommandSource`: the loop calls `poll()` once per control step and gets every
frame and control message that arrived since the last call. A streaming source also has
`wait_frame(timeout_s)` (`bwm.deploy.tick.FrameSignal`), which the loop's arrival ticks wait
on between steps. Two implementations:

- `FileSource`: replay of any motion file `bwm.motion.io.read_motion` accepts, streamed at the
  control rate. It can see ahead, so its first poll delivers the look-ahead frames at once.
- `WebSocketSource`: a WebSocket server on a loopback (or LAN) address that a VR rig, a planner
  or another process sends JSON messages to (format: docs/live_control.md and `parse_message`).

WebSocket rather than ZeroMQ: viser already needs `websockets`, so there is no new dependency; a
browser (WebXR headsets, a web planner) can send to it directly; one TCP connection keeps
messages in order, and JSON text is easy to produce and debug from any language. At 50 Hz on a
LAN, TCP's head-of-line blocking is not the limit; a stalled stream is detected by the loop's
hold timeout either way.

Malformed or out-of-order messages are rejected and counted by reason, never raised
(`bwm.deploy.messages` validates them): parsing runs in the server thread and nothing it
receives can reach the loop except a valid `Frame`. `bwm serve` runs the whole server in a
process of its own (`bwm.deploy.stream_process`).
Where the server may listen, the token a client must send first, and the rate, size and
connection limits are in `bwm.deploy.guard`.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

from bwm.deploy.guard import RateLimiter, StreamLimits, check_bind, hello_ok
from bwm.deploy.messages import Frame, Rejected, parse_message
from bwm.motion.io import LAFAN_CSV_FPS
from bwm.motion.motion import Motion

__all__ = [
    "CommandSource",
    "FileSource",
    "Frame",
    "Poll",
    "Rejected",
    "SourceStats",
    "WebSocketSource",
    "parse_message",
]


@dataclass
class Poll:
    """What arrived since the last `poll`."""

    frames: list[Frame] = field(default_factory=list)
    """New frames, oldest first."""
    switch: bool = False
    """A behaviour switch was commanded (the loop discards G_{t-1})."""
    r_safe: float | None = None
    """The newest requested safety radius, if any."""
    ended: bool = False
    """The source has no more frames and never will (end of file)."""
    times_s: list[tuple[float, float]] = field(default_factory=list)
    """(arrived, ready) `time.perf_counter` seconds per frame: its message came in, its frame
    joined the queue. Empty when the source does not time its frames (file replay)."""


@dataclass
class SourceStats:
    """Counters of a source (written by the receiving thread, read by anyone)."""

    accepted: int = 0
    """Valid messages of any type."""
    rejected: collections.Counter = field(default_factory=collections.Counter)
    """Rejected messages by reason."""
    connections: int = 0
    """Clients that connected so far."""

    @property
    def num_rejected(self) -> int:
        """All rejected messages."""
        return sum(self.rejected.values())


@runtime_checkable
class CommandSource(Protocol):
    """Anything that supplies reference frames and control messages to the live loop."""

    stats: SourceStats
    can_see_ahead: bool
    """True when future frames are available ahead of time (file replay)."""

    def poll(self) -> Poll:
        """Everything that arrived since the last call; never blocks, never raises."""

    def close(self) -> None:
        """Release threads and sockets."""


class FileSource:
    """Replay of a motion clip at the control rate, one frame per poll after a look-ahead burst."""

    can_see_ahead = True

    def __init__(self, motion: Motion, lookahead_frames: int = 10) -> None:
        """Stream `motion` (already at the control rate).

        Args:
            motion: The clip; its joint columns must be in control order.
            lookahead_frames: Frames delivered on the first poll beyond the first one.
        """
        self.motion = motion
        self.stats = SourceStats()
        self._next = 0
        self._burst = 1 + lookahead_frames

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        joint_names: tuple[str, ...],
        control_hz: float = 50.0,
        csv_fps: float = LAFAN_CSV_FPS,
        **kw,
    ) -> FileSource:
        """Read any motion format `read_motion` accepts, resampled to `control_hz`.

        `csv_fps` is the frame rate of a .csv file (which does not store one); `kw` go to the
        constructor.
        """
        from bwm.motion.io import read_motion

        return cls(read_motion(path, joint_names, fps=control_hz, csv_fps=csv_fps), **kw)

    def poll(self) -> Poll:
        """The next frame (the first poll: the first 1 + look-ahead frames)."""
        m, n = self.motion, self._burst if self._next == 0 else 1
        stop = min(self._next + n, m.num_frames)
        frames = [
            Frame(m.root_pos_w[i], m.root_quat_w[i], m.joint_pos[i])
            for i in range(self._next, stop)
        ]
        self.stats.accepted += len(frames)
        self._next = stop
        return Poll(frames=frames, ended=stop >= m.num_frames)

    def close(self) -> None:
        """Nothing to release."""


class WebSocketSource:
    """A WebSocket server receiving frames and control messages (`parse_message` format).

    Frames must carry strictly increasing `seq`; a repeated or older one is rejected as
    "out_of_order". Frames are taken as 1 / control_hz apart: `seq` orders them, it does not
    time them, and a gap in `seq` is not interpolated. The newest connection drives: a client
    that connects replaces the previous one (closed, counted as "replaced") and starts its own
    `seq`. Drops are counted by reason in `stats.rejected`: messages by the parse reasons,
    "oversized", "rate_limited" and "overflow"; connections by "auth" (no or wrong token),
    "too_many_connections" and "replaced".
    """

    can_see_ahead = False

    def __init__(
        self,
        num_joints: int,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        limits: StreamLimits | None = None,
    ) -> None:
        """Start listening (port 0 picks a free port; see `.port`).

        Args:
            num_joints: Joint values each frame must carry.
            host: Address to bind; loopback by default (another one needs `token`).
            port: TCP port.
            token: Shared secret every client must send first (None: no greeting needed).
            limits: Message size, rate, queue and connection limits.

        Raises:
            ValueError: `host` is not loopback and no token is given.
        """
        from websockets.sync.server import serve

        check_bind(host, token)
        self.num_joints, self.token = num_joints, token
        self.limits = limits or StreamLimits()
        self.stats = SourceStats()
        self._lock = threading.Lock()
        self._queue: collections.deque = collections.deque(maxlen=self.limits.max_queued_messages)
        self._frame_queued = threading.Condition(self._lock)
        """Notified whenever a frame joins the queue (`wait_frame` waits on it)."""
        self.arrived = threading.Event()
        """Set whenever a valid message joins the queue and `on_queued` did not take it (a
        forwarding thread waits on it)."""
        self.on_queued: Callable[[], bool] | None = None
        """Called by the receiving thread after a valid message joined the queue; True: it took
        the queue's messages, and `arrived` is not set (the stream process forwards them from
        there at once when it can, without waking another thread)."""
        self.polled_arrivals: list[tuple[float, float, float]] = []
        """(arrived, ready, polled) perf_counter times of the frames the last `poll` returned."""
        self._last_seq: int | None = None
        self._open: list = []
        self._active = None
        # A short close timeout: replacing an unresponsive client must not hold up the new one.
        self._server = serve(
            self._handle,
            host,
            port,
            max_size=self.limits.max_message_bytes,
            compression=None,
            close_timeout=1.0,
        )
        self.host, self.port = host, self._server.socket.getsockname()[1]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """ws://host:port of the server."""
        return f"ws://{self.host}:{self.port}"

    def drop(self, reason: str, count: int = 1) -> None:
        """Count `count` dropped messages under `reason`."""
        with self._lock:
            self.stats.rejected[reason] += count

    def stats_copy(self) -> SourceStats:
        """A consistent copy of the counters (the server thread keeps writing the originals)."""
        with self._lock:
            s = self.stats
            return SourceStats(s.accepted, collections.Counter(s.rejected), s.connections)

    def _admit(self, conn) -> bool:
        """Count the connection; refuse it over the limit or without the token.

        Connections still owing their token count towards the limit, so silent clients cannot
        pile up server threads.
        """
        from websockets.exceptions import WebSocketException

        with self._lock:
            self.stats.connections += 1
            full = len(self._open) >= self.limits.max_connections
            if not full:
                self._open.append(conn)
        if full:
            self.drop("too_many_connections")
            conn.close(1013, "too many connections")
            return False
        if self.token is not None:
            try:
                first = conn.recv(timeout=self.limits.hello_timeout_s)
            except (TimeoutError, WebSocketException, OSError):  # silent, gone, too big
                first = None
            if not hello_ok(first, self.token):
                self.drop("auth")
                conn.close(1008, "send {type: hello, token} first")
                return False
        with self._lock:
            previous, self._active = self._active, conn
            self._last_seq = None  # each connection numbers its own frames
        if previous is not None:
            self.drop("replaced")
            previous.close(1000, "replaced by a newer connection")
        return True

    def _handle(self, conn) -> None:
        try:
            if self._admit(conn):
                self._serve(conn)
        finally:
            with self._lock:
                if conn in self._open:
                    self._open.remove(conn)
                if self._active is conn:
                    self._active = None

    def _serve(self, conn) -> None:
        from websockets.exceptions import ConnectionClosed, WebSocketException

        limiter = RateLimiter(self.limits.rate_hz, self.limits.burst)
        try:
            for text in conn:
                if conn is not self._active:
                    break
                if not limiter.allow():  # before parsing: a flood costs almost nothing
                    self.drop("rate_limited")
                    continue
                self.receive(text)
        except ConnectionClosed as exc:
            # A client that vanishes mid-message is the stream stopping, which the loop's
            # hold timeout handles; an oversized message is closed by the protocol (1009).
            if exc.sent is not None and exc.sent.code == 1009:
                self.drop("oversized")
        except (WebSocketException, OSError):
            pass

    def receive(self, text: str | bytes) -> None:
        """Validate and queue one message (the server thread calls this; public for tests)."""
        arrived = time.perf_counter()
        with self._lock:
            try:
                kind, value = parse_message(text, self.num_joints)
                if kind == "frame":
                    seq, value = value  # ty: ignore[not-iterable]
                    if self._last_seq is not None and seq <= self._last_seq:
                        raise Rejected("out_of_order")
                    self._last_seq = seq
            except Rejected as exc:
                self.stats.rejected[exc.reason] += 1
                return
        if kind != "hello":
            self._enqueue(kind, value, arrived)

    def _enqueue(self, kind: str, value: object, arrived: float) -> None:
        """Queue a valid message; a full queue drops its oldest.

        A dropped message was counted as accepted when queued, and is also counted as
        "overflow".
        """
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self.stats.rejected["overflow"] += 1
            self._queue.append((kind, value, arrived, time.perf_counter()))
            self.stats.accepted += 1
            if kind == "frame":
                self._frame_queued.notify_all()
        if self.on_queued is None or not self.on_queued():
            self.arrived.set()

    def _first_frame_ready(self) -> float | None:
        """Ready time of the oldest queued frame (None: none); call with the lock held."""
        return next((ready for kind, _, _, ready in self._queue if kind == "frame"), None)

    def wait_frame(self, timeout_s: float) -> float | None:
        """Wait up to `timeout_s` for a frame that the next `poll` returns (arrival ticks).

        Returns:
            When the oldest such frame joined the queue (`time.perf_counter`), or None if none
            came in time.
        """
        with self._lock:
            if (ready := self._first_frame_ready()) is None and timeout_s > 0:
                self._frame_queued.wait(timeout_s)
                ready = self._first_frame_ready()
        return ready

    def poll(self) -> Poll:
        """Drain the queue: frames in order, whether a switch came, the newest R_safe."""
        out = Poll()
        with self._lock:
            items = list(self._queue)
            self._queue.clear()
        for kind, value, arrived, ready in items:
            if kind == "frame":
                out.frames.append(value)
                out.times_s.append((arrived, ready))
            elif kind == "switch":
                out.switch = True
            else:
                out.r_safe = value
        now = time.perf_counter()
        self.polled_arrivals = [(a, r, now) for a, r in out.times_s]
        return out

    def close(self) -> None:
        """Stop the server and its thread."""
        self._server.shutdown()
        self._thread.join(timeout=5.0)
