"""A command source driven by a human skeleton: `human_frame` messages retargeted live.

`HumanSource` is the WebSocket source of `bwm.deploy.sources` (same port, token, limits,
`frame` / `switch` / `r_safe` messages) that also accepts

    {"type": "human_frame", "seq": int, "t": seconds (optional),
     "skeleton": "smplh52" | "smpl24" (or "joints": [names]),
     "positions": [[x, y, z], ...]}   metres, world frame, z up; null for a joint not seen

Each accepted message is retargeted to a G1 frame by the causal retargeter of `bwm.retarget`
(a few milliseconds), either in the server thread or, with `in_process=True`, in a worker
process fed through a bounded queue (the IK then never holds the control loop's interpreter
lock; a full queue drops the frame as "retarget_busy"). The G1 frame joins the same bounded
queue as sent G1 frames, so the control loop never waits on IK. Bad human frames are
rejected and counted by reason beside the G1 ones: the message's own faults ("human_json",
"unknown_skeleton", "bad_positions", "out_of_order") and the retargeter's frame checks
("missing_joint", "non_finite", "teleport", "bone_length"). A new connection starts a new
stream: the retargeter is reset and starts again from the default pose.

`LatencyProbe`, a loop observer, measures how long a frame (human or robot) takes from
arriving to the first PD target computed with it in the reference window.
"""

from __future__ import annotations

import json
import multiprocessing
import threading
import time

import numpy as np

from bwm.deploy.sources import Frame, Poll, Rejected, WebSocketSource
from bwm.retarget.config import RetargetConfig, default_config
from bwm.retarget.ik import Retargeter
from bwm.retarget.skeleton import SKELETONS, Skeleton, skeleton_from_names
from bwm.robots.base import Robot
from bwm.robots.model import RobotModel

WORKER_QUEUE_FRAMES = 8
"""Human frames waiting for the worker process at most (0.16 s of stream)."""

MAX_HUMAN_JOINTS = 128
"""Largest skeleton a message may declare."""


def parse_human_frame(
    msg: dict, skeletons: dict[tuple[str, ...], Skeleton]
) -> tuple[int, float | None, np.ndarray]:
    """Validate a decoded `human_frame` message; return (seq, t or None, keypoints (K, 3)).

    Args:
        msg: The decoded JSON object.
        skeletons: Cache of skeletons declared by joint names (filled here).

    Raises:
        Rejected: "seq", "bad_t", "unknown_skeleton", "bad_positions" or "missing_joint".
    """
    seq = msg.get("seq")
    if not isinstance(seq, int) or isinstance(seq, bool):
        raise Rejected("seq")
    t = msg.get("t")
    if t is not None and (not isinstance(t, int | float) or isinstance(t, bool) or t != t):
        raise Rejected("bad_t")
    skel = _skeleton(msg, skeletons)
    pos = msg.get("positions")
    if not isinstance(pos, list) or len(pos) != len(skel.joint_names):
        raise Rejected("bad_positions")
    rows = np.full((len(pos), 3), np.nan)
    for i, p in enumerate(pos):
        if p is None:
            continue  # a joint the tracker lost: NaN, which the frame checks reject if needed
        if not isinstance(p, list) or len(p) != 3:
            raise Rejected("bad_positions")
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in p):
            raise Rejected("bad_positions")
        rows[i] = p
    return seq, None if t is None else float(t), skel.keypoints(rows)


def _skeleton(msg: dict, skeletons: dict[tuple[str, ...], Skeleton]) -> Skeleton:
    name, joints = msg.get("skeleton"), msg.get("joints")
    if joints is None:
        if name not in SKELETONS:
            raise Rejected("unknown_skeleton")
        return SKELETONS[name]
    ok = isinstance(joints, list) and 0 < len(joints) <= MAX_HUMAN_JOINTS
    if not ok or not all(isinstance(j, str) for j in joints):
        raise Rejected("unknown_skeleton")
    key = tuple(joints)
    if key not in skeletons:
        try:
            skeletons[key] = skeleton_from_names("human_frame", key)
        except ValueError:  # BwmInputError: a keypoint has no joint among the names
            raise Rejected("missing_joint") from None
        if len(skeletons) > 16:  # a client cycling names must not grow this without bound
            skeletons.pop(next(iter(skeletons)))
    return skeletons[key]


class HumanSource(WebSocketSource):
    """`WebSocketSource` plus `human_frame` messages, retargeted in the server thread."""

    def __init__(
        self,
        robot: Robot,
        *,
        human_height_m: float,
        control_hz: float = 50.0,
        config: RetargetConfig | None = None,
        in_process: bool = False,
        **kw,
    ) -> None:
        """Start listening; `kw` go to `WebSocketSource` (host, port, token, limits).

        Args:
            robot: The robot frames are retargeted to.
            human_height_m: The performer's standing height (sets the scale).
            control_hz: Stream rate assumed when messages carry no `t`.
            config: Retargeter settings.
            in_process: Retarget in a worker process instead of the server thread.
            **kw: `WebSocketSource`'s host, port, token and limits.
        """
        config = config or default_config()
        self.scale = config.robot_height_m / human_height_m
        self._worker = None
        if in_process:
            self.retargeter = None
            self._rm = RobotModel.build(robot)
            self._start_worker(robot, config, human_height_m, control_hz)
        else:
            self.retargeter = Retargeter(
                robot, config, human_height_m=human_height_m, fps=control_hz
            )
            self._rm = self.retargeter.rm
        self._skeletons: dict[tuple[str, ...], Skeleton] = {}
        self._human_seq: int | None = None
        self._human_lock = threading.Lock()
        self.latest_human_w: np.ndarray | None = None
        """Scaled keypoints of the newest accepted human frame, (K, 3) (for the viewer)."""
        self._arrivals: list[tuple[float, float]] = []
        self.polled_arrivals: list[tuple[float, float, float]] = []
        """(arrived, queued, polled) perf_counter times of the frames the last `poll` returned:
        the message came in, its robot frame joined the queue, the loop took it."""
        super().__init__(robot.num_joints, **kw)

    def _admit(self, conn) -> bool:
        admitted = super()._admit(conn)
        if admitted:
            with self._human_lock:
                self._human_seq = None
                if self.retargeter is not None:
                    self.retargeter.reset()
                else:
                    self._inbox.put("reset")  # in order with the frames, never dropped
        return admitted

    def receive(self, text: str | bytes) -> None:
        """Retarget a `human_frame`; hand anything else to `WebSocketSource.receive`."""
        arrived = time.perf_counter()
        if isinstance(text, bytes) or '"human_frame"' not in text:
            self._receive_other(text, arrived)
            return
        try:
            msg = json.loads(text)
        except (ValueError, RecursionError):
            self._drop("human_json")
            return
        if not isinstance(msg, dict) or msg.get("type") != "human_frame":
            self._receive_other(text, arrived)
            return
        try:
            if self._worker is not None:
                self._submit(msg, arrived)
                return
            frame = self._retarget(msg)
        except Rejected as exc:
            self._drop(exc.reason)
            return
        self._enqueue(frame, arrived)

    def _receive_other(self, text: str | bytes, arrived: float) -> None:
        """A robot frame or a control message: `WebSocketSource.receive`, noting arrivals."""
        accepted = self.stats.accepted  # only this (the server) thread changes it
        super().receive(text)
        if self.stats.accepted > accepted:
            with self._lock:
                if self._queue and self._queue[-1][0] == "frame":
                    self._arrivals.append((arrived, time.perf_counter()))

    def _retarget(self, msg: dict) -> Frame:
        with self._human_lock:
            seq, t_s, kp = parse_human_frame(msg, self._skeletons)
            if self._human_seq is not None and seq <= self._human_seq:
                raise Rejected("out_of_order")
            assert self.retargeter is not None, "in-thread retargeting has a retargeter"
            step = self.retargeter.step(kp, t_s)
            if step.rejected is not None:
                raise Rejected(step.rejected)
            self._human_seq = seq
            self.latest_human_w = kp * self.scale
        return self._frame(step.qpos)

    def _frame(self, qpos: np.ndarray) -> Frame:
        a = self._rm.root_qpos_adr
        return Frame(qpos[a : a + 3].copy(), qpos[a + 3 : a + 7].copy(),
                     qpos[self._rm.joint_qpos_adr])  # fmt: skip

    # -- the worker process ---------------------------------------------------------------

    def _start_worker(self, robot: Robot, config, height_m: float, fps: float) -> None:
        ctx = multiprocessing.get_context("spawn")  # no fork of a process running threads
        self._inbox = ctx.Queue(maxsize=WORKER_QUEUE_FRAMES + 2)
        self._outbox = ctx.Queue()
        self._worker = ctx.Process(
            target=_worker_main,
            args=(robot.name, config, height_m, fps, self._inbox, self._outbox),
            daemon=True,
        )
        self._worker.start()
        # Frames sent before the worker has built its model would fill the queue: wait.
        if self._outbox.get(timeout=120.0) != "ready":
            raise RuntimeError("the retargeting worker did not start")
        self._collector = threading.Thread(target=self._collect, daemon=True)
        self._collector.start()

    def _submit(self, msg: dict, arrived: float) -> None:
        with self._human_lock:
            seq, t_s, kp = parse_human_frame(msg, self._skeletons)
            if self._human_seq is not None and seq <= self._human_seq:
                raise Rejected("out_of_order")
            if self._inbox.qsize() >= WORKER_QUEUE_FRAMES:
                raise Rejected("retarget_busy")
            self._human_seq = seq
            self._inbox.put((t_s, kp, arrived))

    def _collect(self) -> None:
        """Results of the worker into the frame queue (a thread of this process)."""
        while True:
            item = self._outbox.get()
            if item is None:
                return
            qpos, kp_scaled, rejected, arrived = item
            if rejected is not None:
                self._drop(rejected)
                continue
            self.latest_human_w = kp_scaled
            self._enqueue(self._frame(qpos), arrived)

    def _enqueue(self, frame: Frame, arrived: float) -> None:
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self.stats.rejected["overflow"] += 1
                if self._arrivals:
                    self._arrivals.pop(0)
            self._queue.append(("frame", frame))
            self._arrivals.append((arrived, time.perf_counter()))
            self.stats.accepted += 1

    def poll(self) -> Poll:
        """As `WebSocketSource.poll`; also notes when the returned human frames arrived."""
        with self._lock:
            arrivals, self._arrivals = self._arrivals, []
        now = time.perf_counter()
        self.polled_arrivals = [(a, q, now) for a, q in arrivals]
        return super().poll()

    def close(self) -> None:
        """Stop the server, then the worker process and its collector."""
        super().close()
        if self._worker is not None:
            self._inbox.put(None)
            self._worker.join(timeout=10.0)
            if self._worker.is_alive():
                self._worker.terminate()
                self._outbox.put(None)
            self._collector.join(timeout=5.0)


def _worker_main(robot_name, config, height_m, fps, inbox, outbox) -> None:
    """The worker process: retarget frames in order until None; "reset" starts a new stream."""
    from threadpoolctl import threadpool_limits

    from bwm.robots import get_robot

    threadpool_limits(1)
    rt = Retargeter(get_robot(robot_name), config, human_height_m=height_m, fps=fps)
    outbox.put("ready")
    while True:
        item = inbox.get()
        if item is None:
            break
        if item == "reset":
            rt.reset()
            continue
        t_s, kp, arrived = item
        step = rt.step(kp, t_s)
        outbox.put((step.qpos, kp * rt.scale, step.rejected, arrived))
    outbox.put(None)


class LatencyProbe:
    """Loop observer: how long each frame took from arriving to the end of the step using it.

    Three spans per frame, in seconds: arrival to its robot frame queued (parsing, and
    retargeting for a human frame), to the loop polling it (waiting for the next control
    tick), and to the end of that step. The step's end is after its PD target and its physics
    step (the plant), so the last span is an upper bound on arrival-to-PD-target; the
    reference's designed look-ahead (a frame is played `lookahead_frames` later) is not in it.
    """

    def __init__(self, source: HumanSource) -> None:
        self.source = source
        self.spans_s: list[tuple[float, float, float]] = []
        """(to queued, to polled, to step end) per frame."""

    @property
    def latencies_s(self) -> list[float]:
        """Arrival to the end of the step, per frame."""
        return [s[2] for s in self.spans_s]

    def __call__(self, snap) -> None:
        """Record the frames polled by the step that just ended."""
        now = time.perf_counter()
        self.spans_s += [(q - a, p - a, now - a) for a, q, p in self.source.polled_arrivals]
        self.source.polled_arrivals = []
