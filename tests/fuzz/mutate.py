"""A seeded corrupter of motion files: case `i` of a seed clip is always the same file.

Each case applies one mutation, picked by the case's own generator, either to the file's fields
(delete one, change its dtype or shape, write extreme values, bad `fps`, bad names, bad
quaternions) or to its bytes (flips, truncation, emptying, appended garbage, a zeroed span).
A case also says what the reader must do: `"same"` (read the seed's motion back), `"refuse"`
(raise `BwmInputError`) or `"either"` (one of the two: a field the reader ignores, or bytes
whose damage may land anywhere).
"""

from __future__ import annotations

import io
import pickle
from dataclasses import dataclass

import numpy as np

FORMATS = ("npz", "npz-qpos", "pkl", "csv")
"""Seed layouts: bwm's npz (root as body 0), the qpos npz variant, GMR's pkl, LAFAN's csv."""
REQUIRED = {
    "npz": ("fps", "joint_pos", "body_pos_w", "body_quat_w"),
    "npz-qpos": ("fps", "joint_pos"),
    "pkl": ("fps", "root_pos", "root_rot", "dof_pos"),
}
"""Fields the reader needs; deleting one must be refused."""
NUMERIC = {
    "npz": ("joint_pos",),
    "npz-qpos": ("joint_pos",),
    "pkl": ("root_pos", "root_rot", "dof_pos"),
}
"""Fields every value of which reaches the clip: NaN or strings there must be refused."""


@dataclass(frozen=True)
class Case:
    """One corrupted file."""

    name: str
    """Mutation label (for the test id)."""
    suffix: str
    """File suffix: .npz, .pkl or .csv."""
    data: bytes
    """The file's bytes."""
    expect: str
    """"same", "refuse" or "either"."""


@dataclass(frozen=True)
class Seed:
    """A clean file in one layout: its bytes and its fields (or CSV rows)."""

    fmt: str
    data: bytes
    fields: dict | np.ndarray


def seed_from_bytes(fmt: str, data: bytes) -> Seed:
    """Parse a clean file written by bwm's writers (trusted: the tests wrote it)."""
    if fmt.startswith("npz"):
        with np.load(io.BytesIO(data)) as f:
            return Seed(fmt, data, {k: f[k] for k in f.files})
    if fmt == "pkl":
        return Seed(fmt, data, pickle.loads(data))
    return Seed(fmt, data, np.loadtxt(io.BytesIO(data), delimiter=",", ndmin=2))


def _dump(seed: Seed, fields) -> bytes:
    buf = io.BytesIO()
    if seed.fmt.startswith("npz"):
        np.savez(buf, **fields)  # object arrays get pickled in: the reader must refuse them
    elif seed.fmt == "pkl":
        pickle.dump(fields, buf)
    else:
        np.savetxt(buf, fields, delimiter=",", fmt="%.17g")
    return buf.getvalue()


# ---- field mutations (npz, pkl) --------------------------------------------------------------
def _delete(rng, seed):
    key = str(rng.choice(sorted(seed.fields)))
    f = {k: v for k, v in seed.fields.items() if k != key}
    return f"delete-{key}", f, "refuse" if key in REQUIRED[seed.fmt] else "either"


def _dtype(rng, seed):
    key = str(rng.choice(NUMERIC[seed.fmt]))
    kind = str(rng.choice(["str", "bytes", "object", "complex"]))
    arr = np.asarray(seed.fields[key])
    new = {"str": arr.astype(str), "bytes": arr.astype(bytes), "object": arr.astype(object)}.get(
        kind, arr.astype(np.complex128)
    )
    return f"dtype-{kind}-{key}", {**seed.fields, key: new}, "refuse"


def _shape(rng, seed):
    key = str(rng.choice(NUMERIC[seed.fmt]))
    arr = np.asarray(seed.fields[key])
    kind = str(rng.choice(["transpose", "flat", "extra-axis", "zero-frames", "one-frame", "cols"]))
    new = {
        "transpose": lambda: arr.T,
        "flat": lambda: arr.reshape(-1),
        "extra-axis": lambda: arr[:, :, None],
        "zero-frames": lambda: arr[:0],
        "one-frame": lambda: arr[:1],
        "cols": lambda: arr[:, :-1],
    }[kind]()
    return f"shape-{kind}-{key}", {**seed.fields, key: new}, "refuse"


def _extreme(rng, seed):
    key = str(rng.choice(NUMERIC[seed.fmt]))
    value = float(rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308]))
    arr = np.array(seed.fields[key], dtype=np.float64)
    idx = tuple(int(rng.integers(n)) for n in arr.shape)
    arr[idx] = value
    # NaN and inf, and 1e308 as an angle, a position or in a quaternion: all refused.
    return f"extreme-{value:g}-{key}", {**seed.fields, key: arr}, "refuse"


_BAD_FPS = [0.0, -30.0, 1e12, 1e-9, np.nan, np.inf, "30", np.array([30.0, 50.0]), np.array([])]


def _fps(rng, seed):
    value = _BAD_FPS[int(rng.integers(len(_BAD_FPS)))]
    return f"fps-{value!r}"[:40], {**seed.fields, "fps": np.asarray(value)}, "refuse"


def _names(rng, seed):
    if "joint_names" not in seed.fields:
        return _fps(rng, seed)
    names = np.array(seed.fields["joint_names"])
    kind = str(rng.choice(["shuffle", "drop", "rename", "numeric", "scalar"]))
    if kind == "shuffle":  # a valid file in another column order: the same clip must come back
        order = rng.permutation(len(names))
        f = {**seed.fields, "joint_names": names[order]}
        cols = seed.fields["joint_pos"]
        f["joint_pos"] = np.concatenate(
            [cols[:, : cols.shape[1] - len(names)], cols[:, -len(names) :][:, order]], 1
        )
        return "names-shuffle", f, "same"
    new = {
        "drop": lambda: names[:-1],
        "rename": lambda: np.where(np.arange(len(names)) == 0, "not_a_joint", names),
        "numeric": lambda: np.arange(len(names), dtype=np.float64),
        "scalar": lambda: np.array("pelvis"),
    }[kind]()
    return f"names-{kind}", {**seed.fields, "joint_names": new}, "refuse"


def _quat(rng, seed):
    key = {"pkl": "root_rot", "npz": "body_quat_w", "npz-qpos": "joint_pos"}[seed.fmt]
    arr = np.array(seed.fields[key], dtype=np.float64)
    frame = int(rng.integers(arr.shape[0]))
    cols = slice(3, 7) if seed.fmt == "npz-qpos" else slice(None)
    scale = float(rng.choice([0.0, 2.0, 0.5]))
    if seed.fmt == "npz":
        arr[frame, 0] *= scale  # the root is body 0
    else:
        arr[frame, cols] *= scale
    return f"quat-x{scale:g}", {**seed.fields, key: arr}, "refuse"


_FIELD_MUTATIONS = (_delete, _dtype, _shape, _extreme, _fps, _names, _quat)


# ---- CSV row mutations --------------------------------------------------------------------------
def _csv_case(rng, seed) -> tuple[str, bytes, str]:
    rows = np.array(seed.fields)
    kind = str(
        rng.choice(["header", "drop-col", "nan", "letters", "ragged", "one-row", "semicolons"])
    )
    if kind == "nan":
        rows[int(rng.integers(rows.shape[0])), int(rng.integers(rows.shape[1]))] = np.nan
    text = _dump(
        seed, rows[:, :-1] if kind == "drop-col" else rows[:1] if kind == "one-row" else rows
    )
    lines = text.decode().splitlines()
    at = int(rng.integers(len(lines)))
    if kind == "header":
        lines.insert(0, ",".join(f"c{i}" for i in range(rows.shape[1])))
    elif kind == "letters":
        lines[at] = lines[at].replace("1", "x", 1) if "1" in lines[at] else "x" + lines[at]
    elif kind == "ragged":
        lines[at] = lines[at] + ",0.5"
    elif kind == "semicolons":
        lines[at] = lines[at].replace(",", ";")
    return f"csv-{kind}", ("\n".join(lines) + "\n").encode(), "refuse"


# ---- byte mutations (any format) ----------------------------------------------------------------
def _bytes_case(rng, seed) -> tuple[str, bytes, str]:
    data = bytearray(seed.data)
    kind = str(rng.choice(["flip", "truncate", "empty", "garbage", "zero-span"]))
    if kind == "flip":
        for _ in range(int(rng.integers(1, 9))):
            data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
    elif kind == "truncate":
        data = data[: int(rng.integers(len(data)))]
    elif kind == "empty":
        data = bytearray()
    elif kind == "garbage":
        data += rng.bytes(int(rng.integers(1, 200)))
    else:
        start = int(rng.integers(len(data)))
        data[start : start + int(rng.integers(1, 64))] = bytes(min(64, len(data) - start))
    return f"bytes-{kind}", bytes(data), "refuse" if kind == "empty" else "either"


def make_case(seed: Seed, index: int) -> Case:
    """Case `index` of `seed`: the same bytes every run."""
    rng = np.random.default_rng([index, FORMATS.index(seed.fmt)])
    suffix = ".csv" if seed.fmt == "csv" else ".pkl" if seed.fmt == "pkl" else ".npz"
    if rng.random() < 0.4:
        name, data, expect = _bytes_case(rng, seed)
    elif seed.fmt == "csv":
        name, data, expect = _csv_case(rng, seed)
    else:
        mutation = _FIELD_MUTATIONS[int(rng.integers(len(_FIELD_MUTATIONS)))]
        name, fields, expect = mutation(rng, seed)
        data = _dump(seed, fields)
    return Case(f"{seed.fmt}-{index:04d}-{name}", suffix, data, expect)
