"""`bwm export`: the deployed step as ONNX, with the metadata a robot-side runtime needs."""

from __future__ import annotations

from pathlib import Path

from bwm.deploy.checkpoint import load_bwm
from bwm.deploy.export import deployment_metadata, export_onnx
from bwm.errors import BwmInputError
from bwm.filter import R_SAFE, FilterCfg
from bwm.robots import get_robot
from bwm.run_config import trained_setup


def export(
    checkpoint: Path, /, onnx: Path, r_safe: float = R_SAFE, robot: str | None = None
) -> int:
    """Export a trained BWM's single deployed step (KV cache and mixture as explicit tensors).

    The control rate, reference window and robot in the metadata are those the checkpoint's
    run trained with (defaults for a checkpoint that stores no run configuration).

    Args:
        checkpoint: A checkpoint written by `bwm train --policy bwm`.
        onnx: Output .onnx file.
        r_safe: Default safety radius recorded in the metadata (it is an input at run time).
        robot: Robot the policy drives (default: the checkpoint's; another one is refused).
    """
    setup = trained_setup(checkpoint)
    if robot is not None and robot != setup.robot:
        raise BwmInputError(
            checkpoint, f"its policy drives {setup.robot!r}, not {robot!r}", "drop --robot"
        )
    model = load_bwm(checkpoint)
    filter_cfg = FilterCfg(r_safe=r_safe)
    meta = deployment_metadata(
        get_robot(setup.robot), model.cfg, filter_cfg, setup.control_hz, setup.window_frames
    )
    path = export_onnx(model, onnx, meta, filter_cfg)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0
