"""Checkpoints: tensors plus plain data, written atomically, read without running any code.

A checkpoint is the nested dict its writer builds (weights, optimiser state, counters, the run's
config). On save every value is reduced to tensors and builtins: a bwm config dataclass or
named tuple becomes a dict tagged with its class (`module:qualname`), a `Path` and a numpy
array are tagged too. The result is written with `torch.save` and read back with
`torch.load(weights_only=True)`, whose unpickler builds tensors and builtins only, so a file
from anywhere cannot run code when it is opened. Tagged classes are rebuilt only from an
allowlist: dataclasses and named tuples defined in a `bwm.` module.

Checkpoints from before this format stored pickled Python objects; they are refused with the
way to convert them: `bwm checkpoint upgrade OLD NEW` (which unpickles, so only for files you
trust).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.resources
import pickle
import subprocess
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

import bwm
from bwm.atomic import atomic_write
from bwm.errors import BwmInputError

if TYPE_CHECKING:
    from bwm.model import BehaviorWorldModel
    from bwm.model.mlp import MLPTracker

FORMAT_KEY = "__bwm_checkpoint__"
"""Payload key holding the format version (absent: not written by this format)."""
FORMAT_VERSION = 2
"""Version 1 was a plain `torch.save` of Python objects (configs pickled as classes)."""
TAG = "__bwm_type__"
"""Key marking an encoded value: "dataclass", "namedtuple", "path" or "ndarray"."""
PRETRAINED = "pretrained"
"""Checkpoint path alias for the checkpoint shipped in `bwm/pretrained/`."""
_UPGRADE_FIX = (
    "convert it with `bwm checkpoint upgrade OLD NEW`, only if you trust where it came from "
    "(converting unpickles it, which can run code)"
)


def code_version() -> str:
    """Bwm's version plus the git commit when run from a checkout."""
    try:
        root = Path(__file__).resolve().parents[2]
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{bwm.__version__}+{sha}" if sha else bwm.__version__


# ---- encoding: Python objects -> tensors and builtins -------------------------------------------
def _class_name(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _is_namedtuple(value: object) -> bool:
    return isinstance(value, tuple) and hasattr(type(value), "_fields")


def encode(value: Any) -> Any:
    """`value` as tensors and builtins only (see the module docstring); raises TypeError."""
    if value is None or isinstance(value, bool | int | float | str | bytes | torch.Tensor):
        return value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        # An instance unpickled from an older bwm lacks the fields added since: they are left
        # out here and take their defaults when decoded.
        fields = {
            f.name: encode(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if hasattr(value, f.name)
        }
        return {TAG: "dataclass", "class": _class_name(type(value)), "fields": fields}
    if _is_namedtuple(value):
        fields = {k: encode(v) for k, v in zip(value._fields, value, strict=True)}
        return {TAG: "namedtuple", "class": _class_name(type(value)), "fields": fields}
    if isinstance(value, tuple | list):
        return type(value)(encode(v) for v in value)
    if isinstance(value, dict):
        return {k: encode(v) for k, v in value.items()}
    if isinstance(value, PurePath):
        return {TAG: "path", "value": str(value)}
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"cannot store a numpy array of dtype {value.dtype} in a checkpoint")
        return {TAG: "ndarray", "value": torch.from_numpy(np.ascontiguousarray(value))}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, torch.dtype | torch.device):
        return value
    raise TypeError(
        f"cannot store a {type(value).__qualname__} in a checkpoint: use tensors, builtins, "
        "paths, numpy arrays, or dataclasses and named tuples defined in bwm"
    )


# ---- decoding: the allowlist ---------------------------------------------------------------------
def allowed_class(name: str) -> type:
    """The bwm dataclass or named tuple `module:qualname` names; ValueError for anything else."""
    module, _, qualname = name.partition(":")
    if not (module == "bwm" or module.startswith("bwm.")) or not qualname:
        raise ValueError(f"class {name!r} is not defined in bwm")
    try:
        obj: Any = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        raise ValueError(f"class {name!r} does not exist in this bwm") from None
    if not isinstance(obj, type) or _class_name(obj) != name:
        raise ValueError(f"{name!r} is not a class defined there")
    if not (dataclasses.is_dataclass(obj) or (issubclass(obj, tuple) and hasattr(obj, "_fields"))):
        raise ValueError(f"class {name!r} is neither a dataclass nor a named tuple")
    return obj


def _build(tag: str, cls: Any, fields: dict) -> Any:
    if tag == "namedtuple":
        unknown = set(fields) - set(cls._fields)
    else:
        names = {f.name for f in dataclasses.fields(cls) if f.init}
        unknown = set(fields) - {f.name for f in dataclasses.fields(cls)}
        fields = {k: v for k, v in fields.items() if k in names}
    if unknown:
        raise ValueError(f"{_class_name(cls)} has no field(s) {sorted(unknown)}")
    try:
        return cls(**fields)
    except (TypeError, ValueError, AttributeError, KeyError, IndexError) as exc:  # __post_init__
        raise ValueError(f"cannot rebuild {_class_name(cls)}: {exc}") from None


def decode(value: Any) -> Any:
    """Inverse of `encode`; raises ValueError on a tag or class it does not admit."""
    if isinstance(value, dict):
        if TAG not in value:
            return {k: decode(v) for k, v in value.items()}
        tag = value[TAG]
        if tag == "path" and isinstance(value.get("value"), str):
            return Path(value["value"])
        if tag == "ndarray" and isinstance(value.get("value"), torch.Tensor):
            return value["value"].numpy()
        if tag in ("dataclass", "namedtuple") and isinstance(value.get("fields"), dict):
            cls = allowed_class(str(value.get("class")))
            if (tag == "dataclass") != dataclasses.is_dataclass(cls):
                raise ValueError(f"{value.get('class')!r} is not a {tag}")
            return _build(tag, cls, {k: decode(v) for k, v in value["fields"].items()})
        raise ValueError(f"unknown encoded value {tag!r}")
    if isinstance(value, tuple | list):
        return type(value)(decode(v) for v in value)
    return value


# ---- files ------------------------------------------------------------------------------------
def resolve_checkpoint(path: str | Path) -> Path:
    """`path`, or for `pretrained` the single checkpoint shipped in `bwm/pretrained/`."""
    if str(path) != PRETRAINED:
        return Path(path)
    folder = importlib.resources.files("bwm") / "pretrained"
    found = (
        sorted(p.name for p in folder.iterdir() if p.name.endswith(".pt"))
        if folder.is_dir()
        else []
    )
    if len(found) != 1:
        raise BwmInputError(
            PRETRAINED,
            f"this bwm ships {len(found)} pretrained checkpoints ({', '.join(found) or 'none'})",
            "name a checkpoint file, e.g. one written by `bwm train`",
        )
    return Path(str(folder / found[0]))


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """Encode `payload` to tensors and builtins and `torch.save` it atomically."""
    data = encode({**payload, FORMAT_KEY: FORMAT_VERSION})
    return atomic_write(path, lambda p: torch.save(data, p))


def load_checkpoint(
    path: str | Path,
    map_location: str | torch.device = "cpu",
    keys: tuple[str, ...] = ("policy", "train_cfg"),
) -> dict:
    """Read a checkpoint written by `save_checkpoint`; one clear error otherwise.

    `keys` must be in it: a run's checkpoint by default (a rank's part names its own). The file
    is read with `weights_only=True`: nothing in it can run code.
    """
    path = resolve_checkpoint(path)
    if not path.is_file():
        raise BwmInputError(
            path, "no such checkpoint", "train one with `bwm train` or check the path"
        )
    try:
        raw = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise BwmInputError(
            path, "holds pickled Python objects (an old checkpoint, or not bwm's)", _UPGRADE_FIX
        ) from None
    except Exception as exc:  # torch reports a bad archive in many exception types
        raise BwmInputError(
            path,
            f"not a readable checkpoint ({type(exc).__name__})",
            "use a file written by `bwm train`",
        ) from None
    if not isinstance(raw, dict) or raw.get(FORMAT_KEY) != FORMAT_VERSION:
        raise BwmInputError(path, "not a bwm checkpoint", "use a file written by `bwm train`")
    try:
        payload = decode(raw)
    except (ValueError, RecursionError) as exc:
        raise BwmInputError(
            path, f"holds data this bwm does not read ({exc})", "use a file written by `bwm train`"
        ) from None
    del payload[FORMAT_KEY]
    if any(k not in payload for k in keys):
        raise BwmInputError(
            path,
            f"not a bwm checkpoint (needs {', '.join(keys)})",
            "use a file written by `bwm train`",
        )
    return payload


OLD_FORMAT_GLOBALS = ("pathlib.Path", "pathlib.PosixPath", "pathlib.WindowsPath")
"""Python objects besides bwm's own config dataclasses that an old checkpoint may hold."""


def _old_format_classes(path: Path) -> list[Any]:
    """The classes an old checkpoint names, if every one is plain data; else one clear error.

    An old checkpoint is tensors, containers, paths and bwm's frozen config dataclasses. A
    dataclass is rebuilt field by field (no `__init__`, no `__post_init__`), so admitting only
    those classes, and no callable, means nothing in the file can run code.
    """
    try:
        names = torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except Exception as exc:
        raise BwmInputError(path, f"not a readable checkpoint ({exc})", "check the file") from None
    classes = []
    for name in names:
        module, _, attr = name.rpartition(".")
        try:
            cls = getattr(importlib.import_module(module), attr) if module else None
        except (ImportError, AttributeError):
            cls = None
        plain = name in OLD_FORMAT_GLOBALS or (
            module.startswith("bwm.")
            and isinstance(cls, type)
            and dataclasses.is_dataclass(cls)
            and "__setstate__" not in vars(cls)
            and "__reduce__" not in vars(cls)
        )
        if not plain:
            raise BwmInputError(
                path,
                f"names {name}, which no bwm checkpoint holds (it could run code when read)",
                "convert only checkpoints written by bwm; this one is refused unread",
            )
        classes.append(cls)
    return classes


def upgrade_checkpoint(old: str | Path, new: str | Path) -> Path:
    """Rewrite a checkpoint of the old pickled format in this one.

    The file is read by torch's restricted unpickler (`weights_only=True`) admitting only the
    plain-data classes it names (`_old_format_classes`): a file naming anything else is refused
    before it is read.
    """
    old = Path(old)
    if not old.is_file():
        raise BwmInputError(old, "no such checkpoint", "check the path")
    classes = _old_format_classes(old)
    try:
        with torch.serialization.safe_globals(classes):
            payload = torch.load(old, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise BwmInputError(old, f"not a readable checkpoint ({exc})", "check the file") from None
    if not isinstance(payload, dict):
        raise BwmInputError(old, "not a bwm checkpoint", "use a file written by `bwm train`")
    payload.pop(FORMAT_KEY, None)
    try:
        return save_checkpoint(new, payload)
    except TypeError as exc:
        raise BwmInputError(old, f"cannot convert ({exc})", "convert it by hand") from None


# ---- the trained network -----------------------------------------------------------------------
def _bad(path: Path, problem: str) -> BwmInputError:
    return BwmInputError(path, problem, "use a file written by `bwm train`")


def _fits(path: Path, build, weights: dict) -> None:
    """Refuse weights whose names or shapes differ from the network their config describes.

    The network is first built on the meta device (no memory): a config naming absurd sizes
    costs nothing, and the real one is built only for weights that fit it.
    """
    try:
        with torch.device("meta"):
            expected = {k: v.shape for k, v in build().state_dict().items()}
    except (TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise _bad(path, f"its network config cannot be built ({exc})") from None
    got = {k: v.shape for k, v in weights.items()}
    if got != expected:
        diff = sorted(set(got) ^ set(expected)) or [k for k in got if got[k] != expected[k]]
        raise _bad(path, f"its weights do not fit its config (first difference: {diff[0]})")


def load_network(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[Any, BehaviorWorldModel | MLPTracker]:
    """The trained network of a `bwm train` checkpoint, ready to act: (train_cfg, module).

    `path` may be `pretrained` (the checkpoint shipped with bwm). The BWM comes back as its
    `BehaviorWorldModel` (the critic is dropped), the MLP baseline as its `MLPTracker`; neither
    needs the training stack. Evaluation and deployment both call this.
    """
    from bwm.model import BehaviorWorldModel
    from bwm.model.mlp import MLPTracker
    from bwm.observations import FRAME_DIM

    path = resolve_checkpoint(path)
    ck = load_checkpoint(path, device)
    cfg, weights = ck["train_cfg"], ck["policy"]
    if not isinstance(weights, dict) or getattr(cfg, "policy", None) not in ("bwm", "mlp"):
        raise _bad(path, "its config or weights are malformed")
    if not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in weights.items()):
        raise _bad(path, "its weights are not all named tensors")
    m = cfg.model
    if cfg.policy == "mlp":
        critic = weights.get("critic.net.0.weight")
        if not isinstance(critic, torch.Tensor) or critic.ndim != 2:
            raise _bad(path, "has no critic weights")
        dims = (FRAME_DIM, m.state_dim, m.action_dim, critic.shape[1])

        def build() -> BehaviorWorldModel | MLPTracker:
            return MLPTracker(*dims, cfg.mlp_hidden, m)
    else:
        prefix = "model."
        weights = {k[len(prefix) :]: v for k, v in weights.items() if k.startswith(prefix)}

        def build() -> BehaviorWorldModel | MLPTracker:
            return BehaviorWorldModel(m)

    _fits(path, build, weights)
    module = build()
    module.load_state_dict(weights)
    return cfg, module.to(device).eval()
