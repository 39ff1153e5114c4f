"""`bwm export`: the deployed step as ONNX, with the metadata a robot-side runtime needs."""

from __future__ import annotations

from pathlib import Path

from bwm.deploy.checkpoint import load_bwm
from bwm.deploy.export import deployment_metadata, export_onnx
from bwm.filter import R_SAFE, FilterCfg
from bwm.robots import get_robot


def export(checkpoint: Path, /, onnx: Path, r_safe: float = R_SAFE, robot: str = "g1") -> int:
    """Export a trained BWM's single deployed step (KV cache and mixture as explicit tensors).

    Args:
        checkpoint: A checkpoint written by `bwm train --policy bwm`.
        onnx: Output .onnx file.
        r_safe: Default safety radius recorded in the metadata (it is an input at run time).
        robot: Robot the policy drives.
    """
    model = load_bwm(checkpoint)
    filter_cfg = FilterCfg(r_safe=r_safe)
    meta = deployment_metadata(get_robot(robot), model.cfg, filter_cfg)
    path = export_onnx(model, onnx, meta, filter_cfg)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0
