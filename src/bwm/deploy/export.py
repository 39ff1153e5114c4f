"""ONNX export of the single deployed step, with the KV cache and G_{t-1} as explicit tensors.

The graph computes exactly `bwm.controller.control_step` (c_t -> E -> filter against G_{t-1} ->
policy -> (a_t, s_hat_{t+1}, G_t)) for a batch of B robots. Everything the controller carries
between steps is an input and comes back as an output, so a robot-side runtime holds the state
itself:

inputs: window (B, 440), state (B, 67), prev_action (B, 29), cache_k, cache_v
(B, L, W, H, Dh), cache_valid (B, W) bool, cache_pos (B,) int64, cache_t (B,) int64,
mix_weights (B, K), mix_mu (B, K, D), mix_log_sigma (B, K, D), has_mixture (B,) bool,
reset (B,) bool, r_safe (B,);
outputs: action (B, 29) (the policy mean; PD target = default + scale x action), next_state
(B, 67), the new cache (5 tensors), the new mixture (3 tensors), fired (B,) bool, m2 (B,).

`reset` clears a robot's history and mixture before its step (episode start); set
`has_mixture` False for a behaviour switch or a PD hand-off. Metadata (joint order, gains,
default pose, action scale, observation layout, rate, R_safe default) is stored in the model's
metadata_props.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import Tensor, nn

from bwm.atomic import atomic_write
from bwm.checkpoint import resolve_checkpoint
from bwm.controller import Mixture, control_step
from bwm.filter import FilterCfg
from bwm.model import BehaviorWorldModel, KVCache

INPUT_NAMES = (
    "window",
    "state",
    "prev_action",
    "cache_k",
    "cache_v",
    "cache_valid",
    "cache_pos",
    "cache_t",
    "mix_weights",
    "mix_mu",
    "mix_log_sigma",
    "has_mixture",
    "reset",
    "r_safe",
)
OUTPUT_NAMES = (
    "action",
    "next_state",
    "new_cache_k",
    "new_cache_v",
    "new_cache_valid",
    "new_cache_pos",
    "new_cache_t",
    "new_mix_weights",
    "new_mix_mu",
    "new_mix_log_sigma",
    "fired",
    "m2",
)


class DeployedStep(nn.Module):
    """`control_step` as a pure function of explicit tensors (the cache is copied, not written)."""

    def __init__(self, model: BehaviorWorldModel, filter_cfg: FilterCfg) -> None:
        super().__init__()
        self.model, self.filter_cfg = model, filter_cfg

    def forward(
        self,
        window: Tensor,
        state: Tensor,
        prev_action: Tensor,
        cache_k: Tensor,
        cache_v: Tensor,
        cache_valid: Tensor,
        cache_pos: Tensor,
        cache_t: Tensor,
        mix_weights: Tensor,
        mix_mu: Tensor,
        mix_log_sigma: Tensor,
        has_mixture: Tensor,
        reset: Tensor,
        r_safe: Tensor,
    ) -> tuple[Tensor, ...]:
        """One step; see the module docstring for shapes."""
        cache = KVCache(cache_k.clone(), cache_v.clone(), cache_valid, cache_pos, cache_t)
        cache = cache.reset(reset)
        has_prev = has_mixture & ~reset
        prev_action = torch.where(reset[:, None], torch.zeros_like(prev_action), prev_action)
        result, cache = control_step(
            self.model,
            window,
            state,
            prev_action,
            cache,
            Mixture(mix_weights, mix_mu, mix_log_sigma),
            has_prev,
            r_safe,
            self.filter_cfg,
        )
        out = result.out
        return (
            result.action,
            out.next_state,
            *cache.to_tuple(),
            out.weights,
            out.mu,
            out.log_sigma,
            result.fired,
            result.m2,
        )


def example_inputs(model: BehaviorWorldModel, batch: int = 1) -> tuple[Tensor, ...]:
    """Zero inputs of the right shapes and dtypes (a fresh robot)."""
    cfg = model.cfg
    cache = model.empty_cache(batch)
    k, d = cfg.num_mixtures, cfg.latent_dim
    f32 = torch.float32
    return (
        torch.zeros(batch, cfg.window_dim, dtype=f32),
        torch.zeros(batch, cfg.state_dim, dtype=f32),
        torch.zeros(batch, cfg.action_dim, dtype=f32),
        *cache.to_tuple(),
        torch.full((batch, k), 1.0 / k, dtype=f32),
        torch.zeros(batch, k, d, dtype=f32),
        torch.zeros(batch, k, d, dtype=f32),
        torch.zeros(batch, dtype=torch.bool),
        torch.ones(batch, dtype=torch.bool),
        torch.full((batch,), 3.0, dtype=f32),
    )


def export_onnx(
    model: BehaviorWorldModel, path: str | Path, metadata: dict, filter_cfg: FilterCfg | None = None
) -> Path:
    """Write the deployed step to `path` with `metadata` (JSON-encoded values) attached."""
    import onnx

    step = DeployedStep(model.eval(), filter_cfg or FilterCfg()).eval()
    batch = torch.export.Dim("batch")
    shapes = {name: {0: batch} for name in INPUT_NAMES}

    def write(tmp: Path) -> None:
        with torch.no_grad():
            torch.onnx.export(
                step,
                example_inputs(model, 2),
                str(tmp),
                input_names=list(INPUT_NAMES),
                output_names=list(OUTPUT_NAMES),
                dynamic_shapes=shapes,
                dynamo=True,
                external_data=False,
            )
        proto = onnx.load(str(tmp))
        for key, value in metadata.items():
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, json.dumps(value)
        onnx.save(proto, str(tmp))

    return atomic_write(path, write)


def deployment_metadata(
    robot, model_cfg, filter_cfg: FilterCfg, control_hz: float, window_frames: int
) -> dict:
    """What a robot-side runtime needs besides the graph.

    `control_hz` and `window_frames` are the trained run's (`bwm.run_config.trained_setup`): the
    reference frames are one control period apart.
    """
    return {
        "robot": robot.name,
        "joint_names": list(robot.joint_names),
        "stiffness_nm_per_rad": robot.stiffness_nm_per_rad.tolist(),
        "damping_nms_per_rad": robot.damping_nms_per_rad.tolist(),
        "effort_limit_nm": robot.effort_limit_nm.tolist(),
        "default_joint_pos_rad": robot.default_joint_pos_rad.tolist(),
        "action_scale": robot.action_scale.tolist(),
        "pd_target": "default_joint_pos_rad + action_scale * action",
        "control_hz": control_hz,
        "r_safe_default": filter_cfg.r_safe,
        "observation_layout": {
            "state": [
                "projected_gravity(3)",
                "base_ang_vel(3)",
                "torso_lin_acc(3)",
                "joint_pos_minus_default(29)",
                "joint_vel(29)",
            ],
            "window": {
                "frames": window_frames,
                "frame_dt_s": 1.0 / control_hz,
                "per_frame": [
                    "ref_joint_pos(29)",
                    "ref_root_rot6d_in_robot_root(6)",
                    "ref_root_delta_in_prev_ref_root(3)",
                    "ref_root_in_robot_root(3, zero at deployment)",
                    "world_down_in_ref_root(3)",
                ],
            },
        },
        "model": {
            "num_layers": model_cfg.num_layers,
            "attn_window": model_cfg.attn_window,
            "num_heads": model_cfg.num_heads,
            "head_dim": model_cfg.head_dim,
            "latent_dim": model_cfg.latent_dim,
            "num_mixtures": model_cfg.num_mixtures,
        },
    }


def cached_export(model: BehaviorWorldModel, checkpoint: str | Path, metadata: dict) -> Path:
    """The export of `checkpoint`'s step in bwm's cache (`$BWM_CACHE/onnx`), written on first use.

    An export takes tens of seconds; `bwm play/serve --runtime onnx` would otherwise pay it at
    every start. The file is named by the checkpoint's SHA-256 and the torch and bwm versions
    (a new exporter writes a new file); the caller still checks the graph against the model.

    Args:
        model: The `BehaviorWorldModel` loaded from `checkpoint`.
        checkpoint: The checkpoint file the model came from.
        metadata: Attached to a new export (see `export_onnx`).

    Returns:
        The path of the cached file (written atomically, so never half a graph).
    """
    import hashlib

    from bwm import __version__
    from bwm.motion.samples import cache_dir

    # The name `pretrained` stands for the shipped file: hash that file's bytes.
    digest = hashlib.sha256(resolve_checkpoint(checkpoint).read_bytes()).hexdigest()[:24]
    path = cache_dir() / "onnx" / f"{digest}-torch{torch.__version__}-bwm{__version__}.onnx"
    if not path.is_file():
        print(f"exporting the step to ONNX (once; cached as {path})", flush=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        export_onnx(model, path, metadata)
    return path
