"""The worker's outbox channel: order, bound, empty reads, many writing threads, a dead writer."""

from __future__ import annotations

import multiprocessing
import queue
import threading
import time

import pytest

from bwm.deploy.worker import Channel, Worker

CTX = multiprocessing.get_context("spawn")


def _put_numbered(channel: Channel, count, n: int) -> None:
    for i in range(n):
        channel.put(("msg", i))
        with count.get_lock():
            count.value += 1


def _put_from_threads(channel: Channel, threads: int, n: int) -> None:
    def send(t: int) -> None:
        for i in range(n):
            channel.put((t, i, bytes([t]) * 5000))  # larger than one atomic pipe write

    workers = [threading.Thread(target=send, args=(t,)) for t in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()


def test_messages_arrive_in_order_and_empty_reads_raise():
    channel = Channel(CTX, 0)
    with pytest.raises(queue.Empty):
        channel.get_nowait()
    with pytest.raises(queue.Empty):
        channel.get(0.05)
    for i in range(5):
        channel.put({"i": i})
    assert [channel.get(1.0)["i"] for _ in range(5)] == [0, 1, 2, 3, 4]


def test_a_full_channel_holds_the_writer_until_the_reader_takes_one():
    channel, count = Channel(CTX, 2), CTX.Value("i", 0)
    writer = CTX.Process(target=_put_numbered, args=(channel, count, 5), daemon=True)
    writer.start()
    try:
        deadline = time.monotonic() + 60.0
        while count.value < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.5)  # time enough for a third put, had the bound not held it
        assert count.value == 2
        assert channel.get(10.0) == ("msg", 0)
        got = [channel.get(10.0) for _ in range(4)]
        assert got == [("msg", i) for i in range(1, 5)]
        writer.join(10.0)
        assert count.value == 5
    finally:
        writer.kill()


def test_threads_of_one_writer_never_interleave_their_messages():
    channel = Channel(CTX, 4)
    writer = CTX.Process(target=_put_from_threads, args=(channel, 4, 50), daemon=True)
    writer.start()
    try:
        got = [channel.get(30.0) for _ in range(200)]
    finally:
        writer.join(10.0)
        writer.kill()
    for t in range(4):  # each thread's messages whole and in its order
        assert [m[1] for m in got if m[0] == t] == list(range(50))
        assert all(m[2] == bytes([t]) * 5000 for m in got if m[0] == t)


def _crash_after_ready(*, inbox, outbox, ready) -> None:
    ready("up")
    raise SystemExit(3)


def test_reads_after_the_worker_died_raise_empty():
    worker = Worker(_crash_after_ready)
    assert worker.info == "up"
    worker.process.join(30.0)
    assert not worker.alive
    with pytest.raises(queue.Empty):
        worker.get(0.05)
    with pytest.raises(queue.Empty):
        worker.get_nowait()
    worker.close()
