"""The `unitree_hg` messages: Unitree's CRC, the codec's bytes, the loopback transport."""

from __future__ import annotations

import os
import struct
import time

import numpy as np
import pytest

from bwm.deploy.dds import idl
from bwm.deploy.dds.codec import (
    CodecError,
    crc32_words,
    imu_codec,
    low_cmd_codec,
    low_state_codec,
)


def crc_by_definition(words) -> int:
    """CRC-32, polynomial 0x04C11DB7, init all ones, each 32-bit word MSB first, no final XOR."""
    crc = 0xFFFFFFFF
    for word in words:
        for bit in range(31, -1, -1):
            feedback = (crc >> 31) ^ ((int(word) >> bit) & 1)
            crc = (crc << 1) & 0xFFFFFFFF
            if feedback:
                crc ^= 0x04C11DB7
    return crc


def test_crc_matches_the_stm32_vector_and_the_definition(rng):
    # The STM32 CRC unit's published example: one word 0x12345678 gives 0xDF8A8A2B.
    assert crc32_words(np.array([0x12345678], np.uint32)) == 0xDF8A8A2B
    assert crc_by_definition([0x12345678]) == 0xDF8A8A2B
    words = rng.integers(0, 2**32, 250, dtype=np.uint64).astype(np.uint32)
    assert crc32_words(words) == crc_by_definition(words)


def _random(codec, rng):
    msg = {k: v.copy() for k, v in codec.zeros().items()}
    for key, value in msg.items():
        if value.dtype.kind == "f":
            msg[key] = rng.normal(size=value.shape).astype(value.dtype)
        else:
            hi = min(np.iinfo(value.dtype).max, 1000)
            msg[key] = rng.integers(0, hi, size=value.shape).astype(value.dtype)
    return msg


def test_c_struct_sizes_are_unitrees():
    assert low_cmd_codec().c_size == 1004
    assert low_state_codec().c_size == 2092


def test_low_cmd_crc_is_over_the_c_struct(rng):
    codec = low_cmd_codec()
    msg = codec.with_crc(_random(codec, rng))
    # The C struct written out by hand: 2 bytes, 2 padding, 35 motors, 4 reserve words.
    motors = b"".join(
        struct.pack(
            "<B3x5fI",
            *(int(msg["motor_cmd.mode"][i]),),
            *(float(msg[f"motor_cmd.{f}"][i]) for f in ("q", "dq", "tau", "kp", "kd")),
            int(msg["motor_cmd.reserve"][i]),
        )
        for i in range(35)
    )
    c = struct.pack("<2B2x", int(msg["mode_pr"]), int(msg["mode_machine"])) + motors
    c += struct.pack("<4I", *map(int, msg["reserve"]))
    assert len(c) == 1000
    assert int(msg["crc"]) == crc_by_definition(np.frombuffer(c, "<u4"))
    assert codec.crc_ok(msg)
    msg["motor_cmd.kp"][7] += 1.0
    assert not codec.crc_ok(msg)


@pytest.mark.parametrize(
    ("make", "cls"),
    [(low_cmd_codec, idl.LowCmd_), (low_state_codec, idl.LowState_), (imu_codec, idl.IMUState_)],
)
def test_codec_bytes_equal_cyclonedds_serialization(make, cls, rng):
    codec = make()
    msg = _random(codec, rng)
    data = codec.encode(msg)
    ser = cls.deserialize(data).serialize()
    assert ser.ljust(-(-len(ser) // 4) * 4, b"\0") == data  # DataWriter.write pads to 4
    back = codec.decode(data)
    for key, value in msg.items():
        np.testing.assert_array_equal(back[key], value, err_msg=key)


def test_codec_fields_land_in_the_idl_objects(rng):
    codec = low_state_codec()
    msg = _random(codec, rng)
    obj = idl.LowState_.deserialize(codec.encode(msg))
    assert obj.tick == int(msg["tick"])
    assert obj.motor_state[28].q == pytest.approx(float(msg["motor_state.q"][28]))
    assert obj.motor_state[0].mode == int(msg["motor_state.mode"][0])
    assert list(obj.motor_state[3].temperature) == list(msg["motor_state.temperature"][3])
    assert list(obj.imu_state.quaternion) == pytest.approx(list(msg["imu_state.quaternion"]))


def test_decode_refuses_a_short_or_big_endian_sample():
    codec = low_cmd_codec()
    data = codec.encode(codec.zeros())
    with pytest.raises(CodecError):
        codec.decode(data[:100])
    with pytest.raises(CodecError):
        codec.decode(b"\x00\x00" + data[2:])


def test_loopback_transport_delivers_the_bytes():
    from bwm.deploy.dds.transport import DdsNode

    domain = 100 + os.getpid() % 100
    a, b = DdsNode("lo", domain), DdsNode("lo", domain)
    writer = a.writer("rt/lowcmd", idl.LowCmd_)
    reader = b.reader("rt/lowcmd", idl.LowCmd_)
    codec = low_cmd_codec()
    msg = codec.with_crc({k: v.copy() for k, v in codec.zeros().items()})
    deadline = time.monotonic() + 5.0
    while writer.matched == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    writer.write(codec.encode(msg))
    assert reader.wait(2.0)
    got = reader.take()
    assert len(got) == 1 and codec.crc_ok(codec.decode(got[0]))
    a.close()
    b.close()
