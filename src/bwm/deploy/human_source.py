"""A command source driven by a human skeleton: `human_frame` messages retargeted live.

`HumanSource` is the WebSocket source of `bwm.deploy.sources` (same port, token, limits,
`frame` / `switch` / `r_safe` messages) that also accepts

    {"type": "human_frame", "seq": int, "t": seconds (optional),
     "skeleton": "smplh52" | "smpl24" (or "joints": [names]),
     "positions": [[x, y, z], ...]}   metres, world frame, z up; null for a joint not seen

Each accepted message is retargeted to a G1 frame by the causal retargeter of `bwm.retarget`
(a few milliseconds) in the server thread; `bwm serve` runs that server in a process of its
own (`bwm.deploy.stream_process`), so the IK never holds the control loop's interpreter lock.
The G1 frame joins the same bounded queue as sent G1 frames, so the control loop never waits
on IK. Bad human frames are rejected and counted by reason beside the G1 ones: the message's
own faults ("human_json", "unknown_skeleton", "bad_positions", "out_of_order") and the
retargeter's frame checks ("missing_joint", "non_finite", "teleport", "bone_length"). A new
connection starts a new stream: the retargeter is reset and starts again from the default
pose.

`LatencyProbe`, a loop observer, measures how long a frame (human or robot) takes from
arriving to the first PD target computed with it in the reference window (and to the end of
that step, after its physics).
"""

from __future__ import annotations

import json
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from bwm.deploy.sources import Frame, Rejected, WebSocketSource
from bwm.retarget.config import RetargetConfig, default_config
from bwm.retarget.ik import Retargeter
from bwm.retarget.skeleton import SKELETONS, Skeleton, skeleton_from_names
from bwm.robots.base import Robot

if TYPE_CHECKING:  # the stream process imports this module, and no torch
    from bwm.deploy.timing import StepLog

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
        **kw,
    ) -> None:
        """Start listening; `kw` go to `WebSocketSource` (host, port, token, limits).

        Args:
            robot: The robot frames are retargeted to.
            human_height_m: The performer's standing height (sets the scale).
            control_hz: Stream rate assumed when messages carry no `t`.
            config: Retargeter settings.
            **kw: `WebSocketSource`'s host, port, token and limits.
        """
        config = config or default_config()
        self.retargeter = Retargeter(robot, config, human_height_m=human_height_m, fps=control_hz)
        self._rm = self.retargeter.rm
        self._skeletons: dict[tuple[str, ...], Skeleton] = {}
        self._human_seq: int | None = None
        self._human_lock = threading.Lock()
        self.latest_human_w: np.ndarray | None = None
        """Scaled keypoints of the newest accepted human frame, (K, 3) (for the viewer)."""
        super().__init__(robot.num_joints, **kw)

    def _admit(self, conn) -> bool:
        admitted = super()._admit(conn)
        if admitted:
            with self._human_lock:
                self._human_seq = None
                self.retargeter.reset()
        return admitted

    def receive(self, text: str | bytes) -> None:
        """Retarget a `human_frame`; hand anything else to `WebSocketSource.receive`."""
        arrived = time.perf_counter()
        if isinstance(text, bytes) or '"human_frame"' not in text:
            super().receive(text)
            return
        try:
            msg = json.loads(text)
        except (ValueError, RecursionError):
            self.drop("human_json")
            return
        if not isinstance(msg, dict) or msg.get("type") != "human_frame":
            super().receive(text)
            return
        try:
            frame = self._retarget(msg)
        except Rejected as exc:
            self.drop(exc.reason)
            return
        self._enqueue("frame", frame, arrived)

    def _retarget(self, msg: dict) -> Frame:
        with self._human_lock:
            seq, t_s, kp = parse_human_frame(msg, self._skeletons)
            if self._human_seq is not None and seq <= self._human_seq:
                raise Rejected("out_of_order")
            step = self.retargeter.step(kp, t_s)
            if step.rejected is not None:
                raise Rejected(step.rejected)
            self._human_seq = seq
            self.latest_human_w = kp * self.retargeter.scale
        a = self._rm.root_qpos_adr
        q = step.qpos
        return Frame(q[a : a + 3].copy(), q[a + 3 : a + 7].copy(), q[self._rm.joint_qpos_adr])


class LatencyProbe:
    """Loop observer: how long each frame took from arriving to the PD target of its first step.

    Four spans per frame, in seconds: arrival to its robot frame queued (parsing, and
    retargeting for a human frame), to the loop polling it (waiting for the step), to that
    step's PD target (the end of its `pd` stage, before the physics: the latency the control
    period bounds), and to the end of that step (after the plant's physics substeps). The last
    two are the loop's own stage marks (`StepLog.target_s`, `StepLog.end_s`). The reference's
    designed look-ahead (a frame is played `lookahead_frames` later) is in none of them.
    """

    def __init__(self, source, log: StepLog | None = None) -> None:
        """Measure the frames `source` hands the loop whose step log is `log`.

        Args:
            source: Any source with `polled_arrivals`.
            log: The loop's `StepLog` (`LiveLoop.log`); None for a probe called by hand
                outside a loop, whose last two spans then both end at the call.
        """
        self.source, self.log = source, log
        self.spans_s: list[tuple[float, float, float, float]] = []
        """(to queued, to polled, to PD target, to step end) per frame."""

    @property
    def latencies_s(self) -> list[float]:
        """Arrival to the PD target, per frame."""
        return [s[2] for s in self.spans_s]

    def __call__(self, snap) -> None:
        """Record the frames polled by the step that just ended."""
        log = self.log
        if log is None or log.count == 0:
            target = end = time.perf_counter()
        else:
            row = (log.count - 1) % log.capacity
            target, end = float(log.target_s[row]), float(log.end_s[row])
        arrivals = self.source.polled_arrivals
        self.spans_s += [(q - a, p - a, target - a, end - a) for a, q, p in arrivals]
        self.source.polled_arrivals = []
