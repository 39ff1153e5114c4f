"""Command sources: file replay, and the network message validation that never raises."""

from __future__ import annotations

import json
import math

import pytest
from tests.conftest import standing_motion

from bwm.deploy.sources import FileSource, Rejected, WebSocketSource, parse_message

J = 29


def frame_msg(seq, **over) -> str:
    msg = {
        "type": "frame",
        "seq": seq,
        "root_pos": [0.0, 0.0, 0.79],
        "root_quat": [1.0, 0.0, 0.0, 0.0],
        "joint_pos": [0.0] * J,
    }
    msg.update(over)
    return json.dumps(msg)


def test_file_source_bursts_the_lookahead_then_streams(g1):
    src = FileSource(standing_motion(g1, num_frames=20), lookahead_frames=10)
    assert len(src.poll().frames) == 11
    polls = [src.poll() for _ in range(9)]
    assert [len(p.frames) for p in polls] == [1] * 9
    assert polls[-1].ended and not polls[-2].ended


def test_file_source_reads_motion_files(standing_file, g1):
    src = FileSource.from_file(standing_file, g1.joint_names)
    assert src.motion.num_frames == 100 and src.can_see_ahead


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("{not json", "json"),
        ("[1, 2]", "not_object"),
        ('{"type": "dance"}', "type"),
        (frame_msg("7"), "seq"),
        (frame_msg(1, root_pos=[0.0, 0.0]), "bad_root_pos"),
        (frame_msg(1, joint_pos=[0.0] * (J - 1)), "bad_joint_pos"),
        (frame_msg(1, joint_pos=["a"] * J), "bad_joint_pos"),
        (frame_msg(1, joint_pos=[math.nan] * J), "non_finite"),
        (frame_msg(1, root_quat=[2.0, 0.0, 0.0, 0.0]), "quat_norm"),
        ('{"type": "r_safe", "value": -1}', "bad_r_safe"),
        ('{"type": "r_safe", "value": true}', "bad_r_safe"),
        (b"\x00\x01", "binary"),
    ],
)
def test_malformed_messages_are_rejected_with_a_reason(text, reason):
    with pytest.raises(Rejected) as err:
        parse_message(text, J)
    assert err.value.reason == reason


def test_valid_messages_parse():
    kind, (seq, frame) = parse_message(frame_msg(3), J)
    assert (kind, seq, frame.joint_pos.shape) == ("frame", 3, (J,))
    assert parse_message('{"type": "switch"}', J) == ("switch", None)
    assert parse_message('{"type": "r_safe", "value": "inf"}', J) == ("r_safe", math.inf)


def test_socket_source_counts_rejections_and_orders_frames():
    src = WebSocketSource(J, port=0)
    try:
        for text in (frame_msg(0), frame_msg(1), frame_msg(1), frame_msg(0), "junk", frame_msg(2)):
            src.receive(text)
        src.receive('{"type": "switch"}')
        src.receive('{"type": "r_safe", "value": 1.5}')
        poll = src.poll()
        assert len(poll.frames) == 3 and poll.switch and poll.r_safe == 1.5
        assert src.stats.rejected == {"out_of_order": 2, "json": 1}
        assert src.poll().frames == []
    finally:
        src.close()
