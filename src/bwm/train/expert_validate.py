"""The expert's validation: its clips played to their ends in the evaluation physics.

Every clip is played from frame 0 with the deterministic action (the mean), in the evaluation
configuration of the training environment (no noise, randomization, pushes or terminations,
block (iv) zero), by the evaluation's own `rollout_batch`; the learning curve records:

- `path_error_m`: the mean over clips of the mean horizontal root error to the reference;
- `path_sr`: the share of clips that never fail the path criterion, a fall term of
  `bwm.eval.metrics` or the displacement term (the root's horizontal displacement over the last
  2 s differs from the reference's by more than 0.5 m);
- `sr`: the share that pass the whole evaluation criterion (the pose term too);
- `mpkpe_mm`: root-relative MPKPE, as Table 3; `falls`: clips in which a fall term fired.
"""

from __future__ import annotations

import torch
from torch import Tensor

from bwm.eval import metrics as mt
from bwm.eval.config import EvalCfg
from bwm.eval.rollout import end_effector_ids, rollout_batch, score
from bwm.train.expert_config import ValidationCfg


class _MeanActor:
    """The expert as `rollout_batch` calls a policy: its action mean, no filter."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def reset(self, mask: Tensor) -> None:
        """An MLP keeps no history."""

    def act(self, obs, robot, ref) -> tuple[Tensor, Tensor, Tensor]:
        mean = self.policy.action_mean(obs)
        n = mean.shape[0]
        return mean, torch.zeros(n, dtype=torch.bool), torch.zeros(n)


def path_scores(data: dict[str, Tensor], cfg: ValidationCfg, end_effectors: Tensor, dt_s: float):
    """(path error (B,) m, path success (B,) bool, fell (B,) bool) of a `rollout_batch` result."""
    v = data["valid"]
    rp, fp = data["robot_body_pos_w"], data["ref_body_pos_w"]
    err = (rp[:, :, 0, :2] - fp[:, :, 0, :2]).norm(dim=-1)
    ecfg = EvalCfg(displacement_error_m=cfg.drift_m, displacement_window_s=cfg.window_s)
    terms = mt.frame_failures(data, ecfg, end_effectors, False, dt_s)
    path_failed = mt.any_failure(terms, (*mt.FALL_TERMS, "displacement"))
    fell = (mt.any_failure(terms, mt.FALL_TERMS) & v).any(1)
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
    ee = end_effector_ids(env.robot)
    err, ok, fell = path_scores(data, cfg, ee, dt)
    rows = score(data, "standard", EvalCfg(), ee, dt)
    per_clip = {f"clip/{name}/path_error_m": float(e) for name, e in zip(names, err, strict=True)}
    return {
        "path_error_m": float(err.mean()),
        "path_sr": float(ok.float().mean()),
        "sr": sum(r["success"] for r in rows) / len(rows),
        "mpkpe_mm": sum(r["mpkpe_mm"] for r in rows) / len(rows),
        "falls": float(fell.sum()),
    } | per_clip
