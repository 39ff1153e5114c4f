"""The stream served from its own process: the same checks and counts, only valid frames come
back, at most a bounded amount per poll, the newest winning."""

from __future__ import annotations

import collections
import functools
import json
import socket
import time

import numpy as np
import pytest
from tests.deploy.slow_source import SlowToReport
from tests.deploy.test_human_source import _msg, capture  # noqa: F401 (a fixture)
from tests.deploy.test_stream_guard import J, frame
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from bwm.deploy.guard import StreamLimits
from bwm.deploy.human_source import LatencyProbe
from bwm.deploy.stream_process import ProcessSource, human_source, websocket_source


def drain(source: ProcessSource, until, after_poll=None, timeout_s: float = 20.0) -> list:
    """Poll until `until()` holds; every frame polled meanwhile (no timing is asserted)."""
    got, deadline = [], time.monotonic() + timeout_s
    while not until():
        assert time.monotonic() < deadline, "the stream process did not get there"
        got += source.poll().frames
        if after_poll is not None:
            after_poll(None)
        time.sleep(0.005)
    return got


def test_frames_controls_and_garbage_cross_as_valid_frames_and_counts():
    src = ProcessSource(websocket_source(J, port=0))
    try:
        with connect(src.url) as ws:
            for s in range(5):
                ws.send(frame(s))
            for bad in ("{not json", "[1, 2]", frame(2), b"binary"):
                ws.send(bad)
            ws.send(json.dumps({"type": "switch"}))
            ws.send(json.dumps({"type": "r_safe", "value": 1.5}))
        polls = []
        deadline = time.monotonic() + 20
        while src.stats.accepted + src.stats.num_rejected < 11:
            assert time.monotonic() < deadline
            polls.append(src.poll())
            time.sleep(0.005)
        assert sum(len(p.frames) for p in polls) == 5
        assert any(p.switch for p in polls) and [p.r_safe for p in polls if p.r_safe] == [1.5]
        times = [t for p in polls for t in p.times_s]
        assert len(times) == 5 and all(a <= r for a, r in times)
    finally:
        src.close()
    assert not src.alive
    assert src.stats.accepted == 7
    assert src.stats.rejected == {"json": 1, "not_object": 1, "out_of_order": 1, "binary": 1}


def test_the_ready_message_comes_before_any_batch():
    # The forwarder's first batch always carries counters; were it started before `ready`, a
    # source slow to report its address would let that batch reach the parent first.
    src = ProcessSource(functools.partial(SlowToReport, J, port=0))
    try:
        assert src.port > 0 and src.num_joints == J
    finally:
        src.close()


def test_the_token_rule_holds_in_the_process():
    with pytest.raises(ValueError, match="without a token"):
        websocket_source(J, host="0.0.0.0", port=0)  # refused before anything is spawned
    src = ProcessSource(websocket_source(J, port=0, token="s3cret"))
    try:
        with connect(src.url) as ws:
            ws.send(frame(0))
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=5)
        with connect(src.url) as ws:
            ws.send(json.dumps({"type": "hello", "token": "s3cret"}))
            ws.send(frame(0))
        frames = drain(src, lambda: src.stats.accepted == 1)
        frames += src.poll().frames
    finally:
        src.close()
    assert len(frames) == 1 and src.stats.rejected == {"auth": 1}


def test_a_port_in_use_is_an_oserror():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(OSError):
            ProcessSource(websocket_source(J, port=s.getsockname()[1]))


def test_a_flood_is_counted_in_full_and_polls_stay_bounded():
    limits = StreamLimits(rate_hz=1e6, burst=10**6)
    src = ProcessSource(
        websocket_source(J, port=0, limits=limits), max_batches=2, max_frames_per_batch=5
    )
    sent = 300
    try:
        with connect(src.url) as ws:
            for s in range(sent):  # frame s carries s in its root height
                ws.send(frame(s).replace("[0.0, 0.0, 0.79]", f"[0, 0, {s}]"))
        got, sizes, deadline = [], [], time.monotonic() + 20
        while src.stats.accepted < sent:
            assert time.monotonic() < deadline
            poll = src.poll()
            sizes.append(len(poll.frames))
            got += poll.frames
    finally:
        src.close()
    seqs = [int(f.root_pos_w[2]) for f in got]
    assert max(sizes) <= 2 * 5  # per poll: at most max_batches x max_frames_per_batch
    assert seqs == sorted(set(seqs)) and seqs[-1] == sent - 1  # in order, the newest last
    assert len(seqs) + src.stats.rejected.get("overflow", 0) == sent  # the rest: overflow


def test_human_frames_are_retargeted_in_the_process(g1, capture):  # noqa: F811
    motion, kp = capture
    src = ProcessSource(human_source("g1", human_height_m=1.32, port=0))
    probe = LatencyProbe(src)
    frames = []
    try:
        assert src.latest_human_w is None
        with connect(src.url) as ws:
            for i in range(len(kp)):  # one at a time: this checks results, not throughput
                ws.send(_msg(i, kp[i]))
                frames += drain(src, lambda i=i: src.stats.accepted == i + 1, probe)
            ws.send(_msg(len(kp), kp[-1] + np.array([3.0, 0.0, 0.0])))  # a teleport
            drain(src, lambda: src.stats.num_rejected == 1)
    finally:
        src.close()
    assert src.stats.rejected == {"teleport": 1} and src.latest_human_w is not None
    got = np.stack([f.root_pos_w for f in frames])
    assert np.linalg.norm(got - motion.root_pos_w, axis=-1)[5:].max() < 0.02
    assert len(probe.spans_s) == len(kp)
    assert all(0 < q <= p <= t == e for q, p, t, e in probe.spans_s)  # no loop: both at the call


class _ArrivesDuringDrain:
    """A source where one more frame is accepted right after each drain (the race in a flood)."""

    def __init__(self) -> None:
        self.queued, self.accepted, self.rejected = 3, 3, {}

    def poll(self):
        from bwm.deploy.sources import Frame, Poll

        n = self.queued
        frames = [Frame(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(J)) for _ in range(n)]
        self.queued, self.accepted = 1, self.accepted + 1  # the next one arrives, counted
        return Poll(frames=frames, times_s=[(0.0, 0.0)] * n)

    def drop(self, reason: str, count: int = 1) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + count

    def stats_copy(self):
        from bwm.deploy.sources import SourceStats

        return SourceStats(accepted=self.accepted, rejected=collections.Counter(self.rejected))


def test_a_batch_never_counts_a_frame_it_does_not_carry():
    from bwm.deploy.stream_process import _batch, _unpack

    source, delivered = _ArrivesDuringDrain(), 0
    for _ in range(3):
        batch = _batch(source, 10, None)
        delivered += len(_unpack(batch.frames, J)[0])
        assert batch.stats is not None and batch.stats[0] <= delivered


def test_the_receiving_thread_sends_when_a_slot_is_free_else_leaves_it_to_the_forwarder():
    import multiprocessing
    import queue
    import threading

    from bwm.deploy.sources import WebSocketSource
    from bwm.deploy.stream_process import _Forwarder, _unpack
    from bwm.deploy.worker import Channel

    source = WebSocketSource(J, port=0)
    outbox = Channel(multiprocessing.get_context("spawn"), 1)
    forward = _Forwarder(source, outbox, 32)
    source.on_queued = forward.now
    try:
        source.receive(frame(0))  # a free slot: sent by this thread, `arrived` left unset
        assert not source.arrived.is_set()
        assert len(_unpack(outbox.get(1.0).frames, J)[0]) == 1
        source.receive(frame(1))  # sent: the slot is taken again
        source.receive(frame(2))  # no slot: queued, and the forwarder is woken
        assert source.arrived.is_set()
        source.arrived.clear()
        with forward.lock:  # a send under way elsewhere: this thread does not wait for it
            source.receive(frame(3))
        assert source.arrived.is_set()
        assert len(_unpack(outbox.get(1.0).frames, J)[0]) == 1  # frame 1
        with pytest.raises(queue.Empty):
            outbox.get_nowait()
        stop = threading.Event()
        stop.set()
        forward.run(stop, 0.01)  # stopped: sends nothing
        assert forward.now()  # a free slot now: frames 2 and 3 go together, in order
        rows, times = _unpack(outbox.get(1.0).frames, J)
        assert len(rows) == 2 and times[0][1] < times[1][1]
    finally:
        source.close()
