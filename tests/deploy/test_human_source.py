"""`bwm serve --source human`: human_frame messages retargeted live, bad ones counted."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.conftest import standing_motion
from tests.retarget.human import as_human

from bwm.deploy.human_source import HumanSource, LatencyProbe
from bwm.retarget.ik import build_retarget_model
from bwm.retarget.skeleton import ALL_KEYPOINTS


@pytest.fixture
def source(g1):
    s = HumanSource(g1, human_height_m=1.32, port=0)
    yield s
    s.close()


@pytest.fixture(scope="module")
def capture(g1):
    rm = build_retarget_model(g1)
    motion = standing_motion(g1, num_frames=20)
    return motion, as_human(rm, motion).keypoints_w


def _msg(seq: int, kp: np.ndarray, **extra) -> str:
    positions = [None if np.isnan(p).any() else p.tolist() for p in kp]
    return json.dumps(
        {
            "type": "human_frame",
            "seq": seq,
            "joints": list(ALL_KEYPOINTS),
            "positions": positions,
            **extra,
        }
    )


def test_human_frames_become_robot_frames(source, capture):
    motion, kp = capture
    for i in range(len(kp)):
        source.receive(_msg(i, kp[i]))
    frames = source.poll().frames
    assert len(frames) == len(kp) and source.stats.num_rejected == 0
    assert len(source.polled_arrivals) == len(kp)
    got = np.stack([f.root_pos_w for f in frames])
    assert np.linalg.norm(got - motion.root_pos_w, axis=-1)[5:].max() < 0.02
    assert source.latest_human_w is not None


def test_robot_frames_still_pass_through(source, g1):
    frame = {
        "type": "frame",
        "seq": 0,
        "root_pos": [0, 0, 0.8],
        "root_quat": [1, 0, 0, 0],
        "joint_pos": [0.0] * g1.num_joints,
    }
    source.receive(json.dumps(frame))
    assert len(source.poll().frames) == 1


def _bad_messages(kp: np.ndarray) -> dict[str, str]:
    k = ALL_KEYPOINTS.index
    missing = kp.copy()
    missing[k("left_knee")] = np.nan
    inf = kp.copy()
    inf[k("neck"), 2] = np.inf
    long_arm = kp.copy()
    long_arm[k("right_elbow")] += 0.6 * (kp[k("right_elbow")] - kp[k("right_shoulder")])
    return {
        "missing_joint": _msg(1, missing),
        "non_finite": _msg(1, inf),
        "teleport": _msg(1, kp + np.array([3.0, 0.0, 0.0])),
        "bone_length": _msg(1, long_arm),
        "out_of_order": _msg(0, kp),
        "unknown_skeleton": json.dumps(
            {"type": "human_frame", "seq": 1, "skeleton": "nope", "positions": []}
        ),
        "bad_positions": json.dumps(
            {"type": "human_frame", "seq": 1, "skeleton": "smpl24", "positions": [[0, 0]] * 24}
        ),
        "human_json": '{"type": "human_frame", "seq": ',
    }


@pytest.mark.parametrize(
    "reason",
    [
        "missing_joint",
        "non_finite",
        "teleport",
        "bone_length",
        "out_of_order",
        "unknown_skeleton",
        "bad_positions",
        "human_json",
    ],
)
def test_each_bad_human_frame_is_rejected_and_counted(source, capture, reason):
    _, kp = capture
    source.receive(_msg(0, kp[0]))
    source.poll()
    source.receive(_bad_messages(kp[1])[reason])
    assert source.stats.rejected == {reason: 1}
    assert source.poll().frames == []
    source.receive(_msg(2, kp[1]))  # the stream goes on
    assert len(source.poll().frames) == 1


def test_latency_probe_measures_polled_frames(source, capture):
    _, kp = capture
    probe = LatencyProbe(source)
    source.receive(_msg(0, kp[0]))
    source.poll()
    probe(None)
    assert len(probe.spans_s) == 1
    queued, polled, target, ended = probe.spans_s[0]
    assert 0 < queued <= polled <= target == ended < 5.0  # no loop: both end at the call


def test_serve_source_human_drives_the_policy(
    checkpoint_path, capture, capsys, monkeypatch, one_thread, connect_when_listening
):
    import io
    import socket
    import sys
    import threading
    import time

    from bwm.cli.play import LiveOptions, serve

    _, kp = capture
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    result = {}
    args = {
        "port": port,
        "viewer_port": None,
        "live": LiveOptions(duration_s=2.5),
        "source": "human",
        "human_height_m": 1.32,
    }
    thread = threading.Thread(target=lambda: result.update(rc=serve(checkpoint_path, **args)))
    thread.start()
    ws = connect_when_listening(port, 20)
    with ws:
        for seq in range(40):
            ws.send(_msg(seq, kp[min(seq, len(kp) - 1)]))
            time.sleep(0.02)
    thread.join(timeout=30)
    out = capsys.readouterr().out
    assert result == {"rc": 0}
    assert "running: policy running" in out
    assert "(arrival tick)" in out  # `--tick auto`: human frames are stepped on arrival
