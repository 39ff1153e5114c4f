"""The run configuration a checkpoint stores, read back as plain data below the training stack.

`bwm train` stores its `TrainCfg` in every checkpoint twice: as a tagged dataclass
(`train_cfg`, rebuilt whole by `bwm.train.run.cfg_from_checkpoint`) and as plain data
(`train_cfg_dict`: `dataclasses.asdict`, nothing but dicts, lists, numbers, strings and paths).
Evaluation, export and the live loop must not import the environment or the training stack, so
they read the plain copy through `trained_setup`: the robot, the scene (physics step, control
decimation, floor friction, box slots) and the reference window the policy trained with. A
checkpoint whose configuration predates those fields gets the defaults, as `hold` and the peer
trackers (which have no run configuration) do.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bwm.errors import BwmInputError
from bwm.sim.scene import SceneCfg


def _from_plain(tp, value):
    """`value` (plain data: dicts, lists, numbers, strings) as type `tp`."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_plain(tp, value)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        return _from_plain(next(a for a in args if a is not type(None)), value)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_plain(args[0], v) for v in value)
        return tuple(_from_plain(a, v) for a, v in zip(args, value, strict=True))
    if tp is Path:
        return Path(value)
    if tp is float and isinstance(value, int):
        return float(value)
    return value


def from_plain(cls, data):
    """A config dataclass `cls` from `dataclasses.asdict` output (or the dataclass itself).

    Checkpoints store configurations as plain data; this rebuilds them, nested dataclasses,
    tuples and paths included. Unknown keys are an error (a config from other code); missing
    keys take the field's default.
    """
    if isinstance(data, cls):
        return data
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {sorted(unknown)}")
    return cls(**{k: _from_plain(hints[k], v) for k, v in data.items() if k in names})


@dataclass(frozen=True, kw_only=True)
class TrainedSetup:
    """What a policy was trained on, as evaluation and deployment rebuild it."""

    robot: str = "g1"
    """Registered robot name (`bwm.robots.get_robot`)."""
    scene: SceneCfg = field(default_factory=SceneCfg)
    """The training scene: physics step, decimation (so the control rate), friction, slots."""
    window_frames: int = 10  # paper 3.2
    """Reference frames per window the network reads."""
    env: dict[str, Any] = field(default_factory=dict)
    """The whole environment config as plain data ({} when the run stored none); `bwm.cli`
    rebuilds the `EnvCfg` from it with `from_plain`."""

    @property
    def control_hz(self) -> float:
        """Policy steps per second (1 / the scene's control period)."""
        return 1.0 / self.scene.control_dt_s


def setup_from_plain(run: dict[str, Any]) -> TrainedSetup:
    """The `TrainedSetup` of a plain `TrainCfg` dict (defaults for what it lacks).

    Raises:
        ValueError: When the scene or the network sizes do not fit this code.
    """
    from bwm.observations import frame_dim
    from bwm.robots import get_robot

    robot = run.get("robot", "g1")
    env = dict(run.get("env") or {})
    window = (run.get("model") or {}).get("window_dim")
    frames = TrainedSetup.window_frames
    if window is not None:
        frames, rest = divmod(window, frame_dim(get_robot(robot).num_joints))
        if rest:
            raise ValueError(f"model.window_dim {window} is no whole number of frames")
    return TrainedSetup(
        robot=robot,
        scene=from_plain(SceneCfg, env.get("scene") or {}),
        window_frames=frames,
        env=env,
    )


def trained_setup(path: str | Path) -> TrainedSetup:
    """The robot, scene and window a checkpoint's policy trained with (plain data only).

    Raises:
        BwmInputError: When the file is no checkpoint, or its configuration does not fit.
    """
    from bwm.checkpoint import load_checkpoint

    run = load_checkpoint(path).get("train_cfg_dict") or {}
    try:
        return setup_from_plain(run)
    except (TypeError, ValueError, KeyError) as exc:
        raise BwmInputError(
            path, f"its run configuration does not fit this code ({exc})", "retrain or upgrade"
        ) from None
