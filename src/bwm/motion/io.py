"""Readers and writers for the motion formats users have.

- `.npz`, tracking NPZ (BeyondMimic / mjlab / holosoma): `fps`, `joint_pos`, optional
  `joint_names`, `body_pos_w`, `body_quat_w` (w, x, y, z), `body_names`. Two variants exist:
  `joint_pos` with the 7 root values first (x, y, z, qw, qx, qy, qz; holosoma, BeyondMimic's
  `csv_to_npz` qpos) or with the joints only, the root then being body 0 (the pelvis) of
  `body_pos_w` / `body_quat_w` (mjlab's converter, and bwm's own writer).
- `.csv`, the LAFAN1-G1 convention: no header, one row per frame: root x, y, z, root
  quaternion x, y, z, w, then the joints in the robot's control order; 30 fps unless told.
- `.pkl`, GMR's retarget output: a dict with `fps`, `root_pos`, `root_rot` (x, y, z, w),
  `dof_pos` (control order).

Every reader returns a `Motion` at the file's own frame rate; `read_motion` dispatches on the
suffix and resamples to the requested rate. Writers write to a temporary name, then rename.
"""

from __future__ import annotations

import pickle
import warnings
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bwm.atomic import atomic_write
from bwm.errors import BwmInputError
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.quat import from_xyzw, to_xyzw
from bwm.motion.resample import resample
from bwm.motion.safe_pickle import MAX_PICKLE_BYTES, Refused, restricted_loads
from bwm.robots.model import RobotModel

LAFAN_CSV_FPS = 30.0
"""Frame rate of the LAFAN1-G1 CSV convention (the file does not store it)."""
MAX_NPZ_BYTES = 1 << 31
"""Largest total uncompressed size of an `.npz` read (2 GiB): a bigger one is not a clip."""
NUMERIC_KINDS = "iuf"
"""numpy dtype kinds accepted for numbers (ints, unsigned ints, floats; not strings)."""
_ARCHIVE_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    KeyError,
    MemoryError,
)
"""What numpy and zipfile raise on a damaged archive (bad CRC, truncation, object arrays)."""


def _map_joints(
    path: Path, names: tuple[str, ...] | None, cols: np.ndarray, robot_joints: tuple[str, ...]
) -> np.ndarray:
    """Reorder joint columns from the file's order to the robot's control order."""
    if names is None:
        if cols.shape[1] != len(robot_joints):
            raise BwmInputError(
                path,
                f"{cols.shape[1]} joint columns but the robot has {len(robot_joints)} joints",
                "store `joint_names` or write the joints in the robot's control order",
            )
        return cols
    unknown = [n for n in names if n not in robot_joints]
    missing = [n for n in robot_joints if n not in names]
    if unknown or missing:
        raise BwmInputError(
            path,
            f"joint names do not match the robot (unknown: {unknown}, missing: {missing})",
            "retarget to this robot or rename the joints to its MJCF names",
        )
    if len(names) != cols.shape[1]:
        raise BwmInputError(
            path,
            f"{len(names)} joint names for {cols.shape[1]} columns",
            "store one name per joint column",
        )
    return cols[:, [names.index(n) for n in robot_joints]]


def _numeric(path: Path, key: str, value: object) -> np.ndarray:
    """`value` as a float64 array if it holds numbers (strings and objects are refused)."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):  # ragged lists
        arr = np.asarray(None)
    if arr.dtype.kind not in NUMERIC_KINDS:
        raise BwmInputError(
            path, f"`{key}` holds {arr.dtype} values, not numbers", f"store `{key}` as floats"
        )
    return arr.astype(np.float64)


def _fps(path: Path, raw: dict) -> float:
    if "fps" not in raw:
        raise BwmInputError(path, "no `fps` field", "store the frame rate as `fps`")
    fps = _numeric(path, "fps", raw["fps"])
    if fps.size != 1:
        raise BwmInputError(path, f"`fps` has {fps.size} values", "store one frame rate as `fps`")
    return float(fps.reshape(-1)[0])


def _names(path: Path, raw: dict, key: str) -> tuple[str, ...] | None:
    if key not in raw:
        return None
    names = np.asarray(raw[key])
    if names.ndim != 1 or names.dtype.kind not in "US":
        raise BwmInputError(path, f"`{key}` is not a list of names", f"store `{key}` as strings")
    return tuple(str(n) for n in names)


def _array(path: Path, raw, key: str, ndim: int) -> np.ndarray:
    if key not in raw:
        raise BwmInputError(path, f"no `{key}` field", f"store `{key}` (see bwm.motion.io)")
    arr = _numeric(path, key, raw[key])
    if arr.ndim != ndim:
        raise BwmInputError(
            path,
            f"`{key}` has shape {arr.shape}, expected {ndim} dimensions",
            "write one row per frame",
        )
    return arr


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of an `.npz`; one `BwmInputError` for any damage (pickles never load)."""
    fix = "re-export the clip (the file is damaged or not an .npz archive)"
    try:
        with np.load(path, allow_pickle=False) as f:
            if not isinstance(f, np.lib.npyio.NpzFile):
                raise BwmInputError(path, "is a single .npy array, not an .npz archive", fix)
            size = sum(info.file_size for info in f.zip.infolist())
            if size > MAX_NPZ_BYTES:
                raise BwmInputError(path, f"unpacks to {size / 1e9:.1f} GB", "split the clip")
            return {k: f[k] for k in f.files}
    except _ARCHIVE_ERRORS as exc:
        if isinstance(exc, BwmInputError):
            raise
        detail = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise BwmInputError(path, f"not a readable .npz archive ({detail})", fix) from None


def read_npz(path: Path, robot_joints: tuple[str, ...]) -> Motion:
    """Read a tracking NPZ in either variant (see the module docstring)."""
    raw = _load_npz(path)
    fps = _fps(path, raw)
    joint_pos = _array(path, raw, "joint_pos", 2)
    names = _names(path, raw, "joint_names")
    n_joints = len(names) if names is not None else len(robot_joints)
    if joint_pos.shape[1] == n_joints + 7:
        root_pos, root_quat, cols, variant = (
            joint_pos[:, :3],
            joint_pos[:, 3:7],
            joint_pos[:, 7:],
            "qpos",
        )
    elif joint_pos.shape[1] == n_joints:
        body_pos = _array(path, raw, "body_pos_w", 3)
        body_quat = _array(path, raw, "body_quat_w", 3)
        bodies = list(_names(path, raw, "body_names") or ())
        root = bodies.index("pelvis") if "pelvis" in bodies else 0
        if min(body_pos.shape[1], body_quat.shape[1]) <= root:
            raise BwmInputError(
                path,
                f"`body_pos_w` / `body_quat_w` hold no body {root} (the root)",
                "store the pelvis pose as body 0, or name the bodies in `body_names`",
            )
        root_pos, root_quat, cols, variant = (
            body_pos[:, root],
            body_quat[:, root],
            joint_pos,
            "body0",
        )
    else:
        raise BwmInputError(
            path,
            f"`joint_pos` has {joint_pos.shape[1]} columns",
            f"store {n_joints} joints, or 7 root values followed by {n_joints} joints",
        )
    meta = {"format": f"npz-{variant}"}
    meta.update({k: raw[k] for k in raw if k.startswith("object_")})
    return Motion(
        name=path.stem,
        fps=fps,
        root_pos_w=root_pos,
        root_quat_w=root_quat,
        joint_pos=_map_joints(path, names, cols, robot_joints),
        joint_names=robot_joints,
        source=str(path),
        meta=meta,
    )


def read_csv(path: Path, robot_joints: tuple[str, ...], fps: float = LAFAN_CSV_FPS) -> Motion:
    """Read a LAFAN1-G1 CSV (root xyz, root quaternion xyzw, joints; no header)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty file: reported below as 0 columns
            rows = np.loadtxt(path, delimiter=",", ndmin=2, dtype=np.float64)
    except (ValueError, OSError, IndexError) as exc:
        detail = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise BwmInputError(
            path, f"not a numeric CSV ({detail})", "write comma-separated numbers only, no header"
        ) from None
    if rows.shape[1] != 7 + len(robot_joints):
        raise BwmInputError(
            path,
            f"{rows.shape[1]} columns per row",
            f"write 7 root values and {len(robot_joints)} joints per row",
        )
    return Motion(
        name=path.stem,
        fps=fps,
        root_pos_w=rows[:, :3],
        root_quat_w=from_xyzw(rows[:, 3:7]),
        joint_pos=rows[:, 7:],
        joint_names=robot_joints,
        source=str(path),
        meta={"format": "lafan-csv"},
    )


def read_pkl(path: Path, robot_joints: tuple[str, ...]) -> Motion:
    """Read a GMR retarget pickle (`fps`, `root_pos`, `root_rot` xyzw, `dof_pos`).

    With `bwm.motion.safe_pickle`: only builtins and numeric arrays load, nothing runs.
    """
    if path.stat().st_size > MAX_PICKLE_BYTES:
        raise BwmInputError(path, "is larger than 1 GiB", "split the clip")
    try:
        raw = restricted_loads(path.read_bytes())
    except Refused as exc:
        raise BwmInputError(
            path,
            f"not a GMR motion pickle ({exc})",
            "GMR files hold only numbers, names and arrays: re-export it with GMR",
        ) from None
    except Exception as exc:  # a damaged pickle fails in any of ~10 types
        raise BwmInputError(
            path, f"not a readable pickle ({type(exc).__name__})", "re-export it"
        ) from None
    if not isinstance(raw, dict):
        raise BwmInputError(path, f"holds a {type(raw).__name__}, not a dict", "store GMR's dict")
    dof = _array(path, raw, "dof_pos", 2)
    return Motion(
        name=path.stem,
        fps=_fps(path, raw),
        root_pos_w=_array(path, raw, "root_pos", 2),
        root_quat_w=from_xyzw(_array(path, raw, "root_rot", 2)),
        joint_pos=_map_joints(path, None, dof, robot_joints),
        joint_names=robot_joints,
        source=str(path),
        meta={"format": "gmr-pkl"},
    )


_READERS: dict[str, Callable[[Path, tuple[str, ...]], Motion]] = {
    ".npz": read_npz,
    ".csv": read_csv,
    ".pkl": read_pkl,
}


def read_motion(
    path: str | Path,
    robot_joints: tuple[str, ...],
    *,
    fps: float | None = 50.0,
    csv_fps: float = LAFAN_CSV_FPS,
) -> Motion:
    """Read any supported file and resample it to `fps` (None keeps the file's rate)."""
    path = Path(path)
    if not path.is_file():
        raise BwmInputError(path, "no such file", "check the path")
    if path.suffix not in _READERS:
        raise BwmInputError(
            path, f"unknown motion format {path.suffix!r}", f"use one of {', '.join(_READERS)}"
        )
    if path.suffix == ".csv":
        motion = read_csv(path, robot_joints, fps=csv_fps)
    else:
        motion = _READERS[path.suffix](path, robot_joints)
    return motion if fps is None or motion.fps == fps else resample(motion, fps)


def write_npz(path: str | Path, motion: Motion, rm: RobotModel) -> None:
    """Write bwm's NPZ: BeyondMimic's fields (from FK on `rm`) plus joint and body names."""
    kin = forward_kinematics(rm, motion)
    arrays = {
        "fps": np.array([motion.fps]),
        "joint_pos": motion.joint_pos,
        "joint_vel": kin.joint_vel,
        "body_pos_w": kin.body_pos_w,
        "body_quat_w": kin.body_quat_w,
        "body_lin_vel_w": kin.body_lin_vel_w,
        "body_ang_vel_w": kin.body_ang_vel_w,
        "joint_names": np.array(motion.joint_names),
        "body_names": np.array(kin.body_names),
    }
    # The root is stored exactly (FK of a free joint may round its quaternion differently).
    arrays["body_pos_w"][:, 0] = motion.root_pos_w
    arrays["body_quat_w"][:, 0] = motion.root_quat_w
    atomic_write(Path(path), lambda p: np.savez(p, **arrays))  # ty: ignore[invalid-argument-type]


def write_csv(path: str | Path, motion: Motion) -> None:
    """Write the LAFAN1-G1 CSV (no header); the frame rate is not stored."""
    rows = np.concatenate([motion.root_pos_w, to_xyzw(motion.root_quat_w), motion.joint_pos], 1)
    atomic_write(Path(path), lambda p: np.savetxt(p, rows, delimiter=",", fmt="%.17g"))


def write_pkl(path: str | Path, motion: Motion) -> None:
    """Write GMR's retarget pickle."""
    raw = {
        "fps": motion.fps,
        "root_pos": motion.root_pos_w,
        "root_rot": to_xyzw(motion.root_quat_w),
        "dof_pos": motion.joint_pos,
    }

    def dump(p: Path) -> None:
        with open(p, "wb") as f:
            pickle.dump(raw, f)

    atomic_write(Path(path), dump)


def write_motion(path: str | Path, motion: Motion, rm: RobotModel) -> None:
    """Write by suffix: `.npz` (bwm/BeyondMimic), `.csv` (LAFAN1-G1), `.pkl` (GMR)."""
    suffix = Path(path).suffix
    if suffix == ".npz":
        write_npz(path, motion, rm)
    elif suffix == ".csv":
        write_csv(path, motion)
    elif suffix == ".pkl":
        write_pkl(path, motion)
    else:
        raise BwmInputError(path, f"unknown motion format {suffix!r}", "use .npz, .csv or .pkl")
