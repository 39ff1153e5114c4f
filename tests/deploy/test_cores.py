"""Where the live loop and the stream's process run: the loop's core, the others for the rest."""

from __future__ import annotations

import os
import threading

import pytest
from tests.deploy.test_stream_guard import J

from bwm.deploy import cores
from bwm.deploy.cores import available_cores, other_cores, pin_loop, unpin
from bwm.deploy.stream_process import ProcessSource, websocket_source

needs_two = pytest.mark.skipif(len(available_cores()) < 2, reason="needs two cores")


def test_other_cores_are_the_rest_or_none(monkeypatch):
    monkeypatch.setattr(cores, "available_cores", lambda: frozenset({0, 1, 3}))
    assert other_cores(None) is None
    assert other_cores(1) == {0, 3}
    monkeypatch.setattr(cores, "available_cores", lambda: frozenset({2}))
    assert other_cores(2) is None  # one core: the stream shares it, as unpinned


def _in_thread(fn):
    out = {}

    def run():
        try:
            out["value"] = fn()
        except Exception as exc:  # handed to the test
            out["error"] = exc

    t = threading.Thread(target=run)
    t.start()
    t.join()
    if "error" in out:
        raise out["error"]
    return out["value"]


def test_pin_loop_pins_the_calling_thread_only():
    cpu, before = max(available_cores()), os.sched_getaffinity(0)

    def pinned():
        pin_loop(cpu, None)
        inner = _in_thread(lambda: os.sched_getaffinity(0))  # started after: inherits it
        mine = os.sched_getaffinity(0)
        unpin(frozenset(before))
        return mine, inner, os.sched_getaffinity(0)

    mine, inner, after = _in_thread(pinned)
    assert mine == inner == {cpu}
    assert after == before == os.sched_getaffinity(0)  # the caller's thread untouched


def test_pin_loop_refuses_a_core_not_available():
    with pytest.raises(ValueError, match="not available"):
        pin_loop(max(available_cores()) + 1000, None)


@needs_two
def test_the_stream_process_and_all_its_threads_run_on_the_given_cores():
    cpus = frozenset({max(available_cores())})
    src = ProcessSource(websocket_source(J, port=0), cpus=cpus)
    try:
        pid = src._worker.process.pid
        tids = os.listdir(f"/proc/{pid}/task")
        assert len(tids) >= 3  # the main thread, the server's, the forwarder
        assert all(os.sched_getaffinity(int(t)) == cpus for t in tids)
    finally:
        src.close()


@pytest.mark.parametrize("cpus", [frozenset(), frozenset({10_000})])
def test_the_stream_process_refuses_cores_not_available(cpus):
    with pytest.raises(ValueError, match="cpus must be"):
        ProcessSource(websocket_source(J, port=0), cpus=cpus)
