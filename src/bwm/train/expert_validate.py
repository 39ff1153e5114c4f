"""The expert's validation: its clips played to their ends in the evaluation physics.

Every clip is played from frame 0 with the deterministic action (the mean), in the evaluation
configuration of the training environment (no noise, randomization, pushes or terminations,
block (iv) zero), by the evaluation's own `rollout_batch`; the learning curve records:

- `path_error_m`: the mean over clips of the mean horizontal root error to the reference;
- `path_sr`: the share of clips that never fail the path criterion: a relative fall term of
  `bwm.eval.metrics` (`PATH_FALL_TERMS`: pelvis height, tilt or an end effector's height off the
  reference's by the training terminations' margins) or the displacement term (the root's
  horizontal displacement over the last 2 s differs from the reference's by more than 0.5 m);
- `sr`: the share that pass the whole of bwm's evaluation criterion (pose and heading too);
- `mpkpe_mm`: root-relative MPKPE, as Table 3; `falls`: clips in which a relative fall term
  fired.

The path criterion and `falls` keep the relative fall terms they were written with (before the
evaluation gained its absolute fall test), so that a run's curve means the same from its first
validation to its last; `sr` is the evaluation's own verdict of the day.
"""

from __future__ import annotations

import torch
from torch import Tensor

from bwm.eval import metrics as mt
from bwm.eval.config import EvalCfg
from bwm.eval.rollout import rollout_batch, score
from bwm.state import BodyIndex
from bwm.train.expert_config import ValidationCfg

PATH_FALL_TERMS = ("fall_height", "fall_tilt", "fall_end_effector")
"""The relative fall terms of bwm's criterion that the path criterion counts as a fall."""


class _MeanActor:
    """The expert as `rollout_batch` calls a policy: its action mean, no filter."""

    name = "expert"

    def __init__(self, policy) -> None:
        self.policy = policy

    def reset(self, mask: Tensor) -> None:
        """An MLP keeps no history."""

    def act(self, obs, robot, ref) -> tuple[Tensor, Tensor, Tensor]:
        mean = self.policy.action_mean(obs)
        n = mean.shape[0]
        return mean, torch.zeros(n, dtype=torch.bool), torch.zeros(n)


def path_scores(data: dict[str, Tensor], cfg: ValidationCfg, bodies: BodyIndex, dt_s: float):
    """(path error (B,) m, path success (B,) bool, fell (B,) bool) of a `rollout_batch` result."""
    v = data["valid"]
    rp, fp = data["robot_body_pos_w"], data["ref_body_pos_w"]
    root = bodies.root
    err = (rp[:, :, root, :2] - fp[:, :, root, :2]).norm(dim=-1)
    ecfg = EvalCfg(displacement_error_m=cfg.drift_m, displacement_window_s=cfg.window_s)
    terms = mt.frame_failures(data, ecfg, bodies, False, dt_s)
    falls = {k: terms[k] for k in PATH_FALL_TERMS}
    path_failed = mt.any_failure({**falls, "displacement": terms["displacement"]})
    fell = (mt.any_failure(falls) & v).any(1)
    return mt.masked_time_mean(err, v), mt.success(path_failed, v), fell


@torch.no_grad()
def validate(policy, env, cfg: ValidationCfg, names: list[str]) -> dict[str, float]:
    """Play every clip of `env`'s library once (env.num_envs >= clips, `names` theirs)."""
    clips = torch.arange(env.lib.num_clips)
    was_training = policy.training
    policy.eval()
    try:
        data = rollout_batch(env, _MeanActor(policy), clips, fallen=False)
    finally:
        policy.train(was_training)
    dt = env.cfg.scene.control_dt_s
    bodies = BodyIndex.of(env.robot)
    err, ok, fell = path_scores(data, cfg, bodies, dt)
    rows = score(data, "standard", EvalCfg(), bodies, dt)
    per_clip = {f"clip/{name}/path_error_m": float(e) for name, e in zip(names, err, strict=True)}
    return {
        "path_error_m": float(err.mean()),
        "path_sr": float(ok.float().mean()),
        "sr": sum(r["success"] for r in rows) / len(rows),
        "mpkpe_mm": sum(r["mpkpe_mm"] for r in rows) / len(rows),
        "falls": float(fell.sum()),
    } | per_clip
