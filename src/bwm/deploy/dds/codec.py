"""Bytes of the `unitree_hg` messages: the CDR layout on the wire, the C layout the CRC covers.

A message is a dict of numpy arrays keyed by dotted field name (`"motor_cmd.q"`: (35,),
`"imu_state.quaternion"`: (4,), `"crc"`: ()), built and read by `Codec`, which turns it into
the serialized sample CycloneDDS writes (a 4-byte little-endian XCDR header, then each field
aligned to its own size, structs unpadded) and back, without a Python object per motor.

The CRC is Unitree's: the message laid out as the C struct (fields at natural alignment,
structs aligned and padded to their widest member), read as little-endian 32-bit words, all
but the last (the `crc` field itself), fed most significant bit first through CRC-32 with
polynomial 0x04C11DB7, initial value 0xFFFFFFFF, no reflection and no final XOR (the STM32
CRC unit's algorithm). It is computed here with `zlib.crc32`, the reflected form of the same
polynomial, on bit-reversed bytes.
"""

from __future__ import annotations

import zlib

import numpy as np

from bwm.deploy.dds.messages import IMU_STATE, LOW_CMD, LOW_STATE, Spec

Message = dict[str, np.ndarray]
"""Field name -> values (an array of the field's shape)."""

CDR_HEADER_LE = b"\x00\x01\x00\x00"
"""XCDR1 plain CDR, little endian: what CycloneDDS writes for a final struct."""
_ACCEPTED_HEADERS = (b"\x00\x01", b"\x00\x07")  # XCDR1 / XCDR2 little endian: same layout here
_BIT_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


class CodecError(ValueError):
    """A sample that is not a message of this type (size or encoding)."""


def _layout(spec: Spec, c_struct: bool) -> tuple[dict[str, tuple[np.dtype, list[int], int]], int]:
    """Field -> (dtype, byte offsets, array length per struct) and the total size."""
    fields: dict[str, tuple[np.dtype, list[int], int]] = {}

    def align_of(s: Spec) -> int:
        return max(align_of(k) if isinstance(k, tuple) else np.dtype(k).itemsize for _, k, _ in s)

    def walk(s: Spec, prefix: str, offset: int) -> int:
        if c_struct:
            offset = -(-offset // align_of(s)) * align_of(s)
        start = offset
        for name, kind, count in s:
            key = prefix + name
            if isinstance(kind, tuple):
                for _ in range(count):
                    offset = walk(kind, key + ".", offset)
                continue
            dt = np.dtype(kind)
            offset = -(-offset // dt.itemsize) * dt.itemsize
            entry = fields.setdefault(key, (dt, [], count))
            entry[1].extend(offset + i * dt.itemsize for i in range(count))
            offset += count * dt.itemsize
        if c_struct:
            size = -(-(offset - start) // align_of(s)) * align_of(s)
            offset = start + size
        return offset

    return fields, walk(spec, "", 0)


class _Layout:
    """Every field of one byte layout as strided views of one buffer (runs of equal spacing).

    Packing writes into the views and unpacking copies into the buffer first, so neither builds
    an index per call; one layout serves one thread.
    """

    def __init__(self, spec: Spec, c_struct: bool) -> None:
        fields, self.size = _layout(spec, c_struct)
        self.buf = np.zeros(self.size, np.uint8)
        self.fields: list[tuple[str, np.dtype, tuple[int, ...], int, list]] = []
        for key, (dt, offsets, count) in fields.items():
            n = len(offsets) // count
            shape = (n, count) if n > 1 and count > 1 else ((n * count,) if n * count > 1 else ())
            views = [
                (i0, i0 + k, self._view(dt, count, k, base, stride))
                for i0, k, base, stride in _runs(offsets[::count])
            ]
            self.fields.append((key, dt, shape, count, views))

    def _view(self, dt: np.dtype, count: int, n: int, base: int, stride: int) -> np.ndarray:
        strides = (stride, dt.itemsize)
        return np.ndarray((n, count), dt, buffer=self.buf, offset=base, strides=strides)

    def pack(self, msg: Message) -> np.ndarray:
        """The buffer holding `msg` (valid until the next call)."""
        self.buf[:] = 0
        for key, dt, _, count, views in self.fields:
            value = np.asarray(msg[key], dtype=dt).reshape(-1, count)
            for i0, i1, view in views:
                view[...] = value[i0:i1]
        return self.buf

    def unpack(self, raw) -> Message:
        """The fields of `raw` (bytes-like of at least `size` bytes), as arrays of their own."""
        self.buf[:] = np.frombuffer(raw, np.uint8, self.size)
        msg = {}
        for key, _, shape, _, views in self.fields:
            value = views[0][2] if len(views) == 1 else np.concatenate([v for _, _, v in views])
            msg[key] = value.reshape(shape).copy()
        return msg


def _runs(bases: list[int]) -> list[tuple[int, int, int, int]]:
    """(first element, elements, first offset, stride): `bases` cut into equally spaced runs."""
    runs, i = [], 0
    while i < len(bases):
        stride = bases[i + 1] - bases[i] if i + 1 < len(bases) else 0
        j = i + 1
        while j < len(bases) and bases[j] - bases[j - 1] == stride:
            j += 1
        runs.append((i, j - i, bases[i], stride))
        i = j
    return runs


def crc32_words(words: np.ndarray) -> int:
    """Unitree's CRC (module docstring) of 32-bit words (n,), most significant bit first."""
    data = np.ascontiguousarray(words, dtype="<u4").byteswap().tobytes()
    register = ~zlib.crc32(data.translate(_BIT_REVERSED)) & 0xFFFFFFFF
    return int(f"{register:032b}"[::-1], 2)


class Codec:
    """Serialize, parse and checksum one message type (`LOW_CMD`, `LOW_STATE`, `IMU_STATE`).

    It works in buffers of its own: one codec per thread.
    """

    def __init__(self, spec: Spec, has_crc: bool) -> None:
        """Precompute both layouts of `spec`; `has_crc`: its last field is the CRC."""
        self._wire = _Layout(spec, c_struct=False)
        self._c = _Layout(spec, c_struct=True)
        self.has_crc = has_crc
        self.wire_size = len(CDR_HEADER_LE) + (-(-self._wire.size // 4) * 4)
        """Bytes of one serialized sample (header, fields, padding to 4)."""
        self.c_size = self._c.size
        """Bytes of the C struct (Unitree's `sizeof`)."""

    def zeros(self) -> Message:
        """A message with every field zero (arrays of its own)."""
        return self._wire.unpack(bytes(self._wire.size))

    def crc(self, msg: Message) -> int:
        """The CRC over the C struct of `msg`, all words but the last."""
        return crc32_words(self._c.pack(msg).view("<u4")[:-1])

    def with_crc(self, msg: Message) -> Message:
        """`msg` with its `crc` field set (in place; returned for chaining)."""
        msg["crc"] = np.asarray(self.crc(msg), dtype=np.uint32)
        return msg

    def crc_ok(self, msg: Message) -> bool:
        """Whether the `crc` field matches the contents."""
        return int(msg["crc"]) == self.crc(msg)

    def encode(self, msg: Message) -> bytes:
        """The serialized sample of `msg` (what `DataWriter.write` would send)."""
        padding = b"\0" * (self.wire_size - len(CDR_HEADER_LE) - self._wire.size)
        return CDR_HEADER_LE + self._wire.pack(msg).tobytes() + padding

    def decode(self, data: bytes) -> Message:
        """Parse a serialized sample.

        Raises:
            CodecError: A sample of another size or encoding.
        """
        if len(data) < len(CDR_HEADER_LE) + self._wire.size or data[:2] not in _ACCEPTED_HEADERS:
            raise CodecError(f"not a little-endian sample of {self._wire.size} bytes")
        return self._wire.unpack(memoryview(data)[len(CDR_HEADER_LE) :])


def low_cmd_codec() -> Codec:
    """`unitree_hg` LowCmd_ (1004-byte C struct)."""
    return Codec(LOW_CMD, has_crc=True)


def low_state_codec() -> Codec:
    """`unitree_hg` LowState_ (2092-byte C struct)."""
    return Codec(LOW_STATE, has_crc=True)


def imu_codec() -> Codec:
    """`unitree_hg` IMUState_ (the torso IMU; no CRC)."""
    return Codec(IMU_STATE, has_crc=False)
