"""Readers of human motion: joint positions per frame plus the person's height.

- `.npz`, the joint-position convention of holosoma-retargeting and GMR:
  `global_joint_positions` (T, J, 3) in metres, z up, and `height` (metres); optional `fps`
  (default 30) and `joint_names` (else J picks the skeleton: 52 SMPL-H, 22 or 24 SMPL/SMPL-X).
- `.pt`, OMOMO captures as InterMimic / holosoma-retargeting ship them: one float tensor
  (T, D) per file at 30 Hz whose columns 162 to 317 are the 52 SMPL-H joint positions (x, y, z
  each, z up). The files are loaded with `torch.load(weights_only=True)`, which accepts plain
  tensors only and never runs code from the file. They carry no height: pass it.
- `.bvh`, through `bvhio`: world positions of every joint by its forward kinematics; the
  joints are matched to the keypoints by name (`skeleton_from_names`). Y up is turned to z up,
  centimetres are detected and turned to metres.

Every reader returns a `HumanMotion`: keypoints in `ALL_KEYPOINTS` order.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bwm.errors import BwmInputError
from bwm.retarget.skeleton import SKELETONS, SMPL_24, SMPLH_52, Skeleton, skeleton_from_names

OMOMO_FPS = 30.0
"""Frame rate of the OMOMO captures."""
OMOMO_JOINT_COLUMNS = slice(162, 162 + 52 * 3)
"""Columns of the 52 SMPL-H joint positions in an OMOMO tensor row."""
HEIGHT_PER_CHAIN = 0.79
"""Ankle-to-neck chain length over standing height (see `estimate_height_m`)."""
DEFAULT_NPZ_FPS = 30.0
"""Frame rate of a joint-position `.npz` that does not store one."""


@dataclass(frozen=True)
class HumanMotion:
    """One human capture as the retargeter reads it."""

    name: str
    """Clip name (the file stem)."""
    keypoints_w: np.ndarray
    """(T, len(ALL_KEYPOINTS), 3) metres, z up; NaN where the skeleton lacks a keypoint."""
    fps: float
    """Frame rate in Hz."""
    height_m: float | None
    """The person's standing height, if the file knows it."""
    skeleton: str
    """Skeleton name."""


def _skeleton_for(path: Path, num_joints: int, names: tuple[str, ...] | None) -> Skeleton:
    if names is not None:
        if len(names) != num_joints:
            raise BwmInputError(
                path,
                f"{len(names)} joint names for {num_joints} joints",
                "store one name per joint",
            )
        return skeleton_from_names(str(path), names)
    if num_joints == len(SMPLH_52.joint_names):
        return SMPLH_52
    if num_joints in (22, 24):
        return SMPL_24 if num_joints == 24 else _smplx22()
    raise BwmInputError(
        path,
        f"{num_joints} joints and no `joint_names`",
        f"store `joint_names`, or use a known layout ({', '.join(SKELETONS)})",
    )


def _smplx22() -> Skeleton:
    return Skeleton("smplx22", SMPL_24.joint_names[:22], SMPL_24.keypoint_joints)


def _joints(path: Path, arr: np.ndarray) -> np.ndarray:
    if arr.ndim != 3 or arr.shape[-1] != 3 or arr.shape[0] < 2:
        raise BwmInputError(
            path,
            f"joint positions have shape {arr.shape}",
            "store (T >= 2, J, 3) positions in metres",
        )
    return arr.astype(np.float64)


def read_joint_npz(path: Path) -> HumanMotion:
    """Read the joint-position `.npz` convention (see the module docstring)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            raw = {k: f[k] for k in f.files}
    except (ValueError, OSError) as exc:
        raise BwmInputError(path, f"not a readable npz ({exc})", "re-export it") from None
    if "global_joint_positions" not in raw:
        raise BwmInputError(
            path,
            "no `global_joint_positions`",
            "store (T, J, 3) joint positions as `global_joint_positions`",
        )
    joints = _joints(path, np.asarray(raw["global_joint_positions"]))
    names = tuple(str(n) for n in raw["joint_names"]) if "joint_names" in raw else None
    skel = _skeleton_for(path, joints.shape[1], names)
    height = float(np.asarray(raw["height"]).reshape(-1)[0]) if "height" in raw else None
    fps = float(np.asarray(raw["fps"]).reshape(-1)[0]) if "fps" in raw else DEFAULT_NPZ_FPS
    return HumanMotion(path.stem, skel.keypoints(joints), fps, height, skel.name)


def read_omomo_pt(path: Path) -> HumanMotion:
    """Read an OMOMO tensor file, tensors only (see the module docstring)."""
    import torch

    try:
        tensor = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or unsafe files
        raise BwmInputError(
            path,
            f"not a plain tensor file ({str(exc)[:200]})",
            "pass OMOMO .pt files that hold one tensor",
        ) from None
    if not isinstance(tensor, torch.Tensor) or tensor.ndim != 2:
        raise BwmInputError(path, "does not hold one (T, D) tensor", "pass an OMOMO .pt file")
    if tensor.shape[1] < OMOMO_JOINT_COLUMNS.stop:
        raise BwmInputError(
            path,
            f"rows have {tensor.shape[1]} values",
            f"OMOMO rows have at least {OMOMO_JOINT_COLUMNS.stop}",
        )
    cols = tensor.detach().to(torch.float64).numpy()[:, OMOMO_JOINT_COLUMNS]
    joints = _joints(path, cols.reshape(len(cols), 52, 3))
    return HumanMotion(path.stem, SMPLH_52.keypoints(joints), OMOMO_FPS, None, SMPLH_52.name)


def read_bvh(path: Path) -> HumanMotion:
    """Read a BVH file's joint world positions with `bvhio` (see the module docstring)."""
    try:
        with warnings.catch_warnings():  # bvhio's own `import glm` warns about PyGLM's rename
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            import bvhio
    except ImportError:
        raise BwmInputError(path, "reading BVH needs bvhio", "pip install bvhio") from None
    try:
        root = bvhio.readAsHierarchy(str(path))
        names = tuple(j.Name for j, _, _ in root.layout())
        num_frames = len(root.Keyframes)
        frames = np.empty((num_frames, len(names), 3))
        for t in range(num_frames):
            root.loadPose(t, recursive=True)
            frames[t] = [tuple(j.PositionWorld) for j, _, _ in root.layout()]
        frame_time = bvhio.readAsBvh(str(path)).FrameTime
    except (OSError, ValueError, IndexError, AttributeError) as exc:
        raise BwmInputError(path, f"not a readable BVH ({exc})", "re-export it") from None
    joints = _joints(path, frames[:, :, [2, 0, 1]])  # y up -> z up, keeping it right-handed
    if np.nanmax(joints[..., 2]) > 10.0:  # a person taller than 10 m is in centimetres
        joints = joints / 100.0
    skel = skeleton_from_names(str(path), names)
    return HumanMotion(path.stem, skel.keypoints(joints), 1.0 / frame_time, None, skel.name)


READERS = {".npz": read_joint_npz, ".pt": read_omomo_pt, ".bvh": read_bvh}


def read_human(path: str | Path) -> HumanMotion:
    """Read any supported human capture by its suffix."""
    path = Path(path)
    if not path.is_file():
        raise BwmInputError(path, "no such file", "check the path")
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        raise BwmInputError(
            path, f"unknown human motion format {path.suffix!r}", f"use one of {', '.join(READERS)}"
        )
    return reader(path)


def estimate_height_m(keypoints_w: np.ndarray) -> float:
    """A person's height from the median length of the chain ankle-knee-hip-pelvis-spine-neck.

    The chain misses the head and the heel and is bent at the hip, so height = chain / 0.79:
    the ratio of the two OMOMO subjects whose heights holosoma-retargeting lists (1.94 m and
    1.65 m; their chains give 0.782 and 0.803). Expect a few per cent of error on others; pass
    the height when it is known.
    """
    from bwm.retarget.skeleton import ALL_KEYPOINTS

    k = {n: i for i, n in enumerate(ALL_KEYPOINTS)}
    chain = ("left_ankle", "left_knee", "left_hip", "pelvis", "spine", "neck")
    seg = [
        np.linalg.norm(keypoints_w[:, k[a]] - keypoints_w[:, k[b]], axis=-1)
        for a, b in itertools.pairwise(chain)
    ]
    return float(np.nanmedian(np.sum(seg, axis=0)) / HEIGHT_PER_CHAIN)
