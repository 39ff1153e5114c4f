"""Full-length sim-to-sim rollouts in MuJoCo and the per-clip scores of paper 4.1.

Every clip is played to its end whatever happens (no terminations, no resets), with the
root-translation block zero, no noise and no randomization (`bwm.env.config.eval_cfg`). A frame
fails by the same deviation criterion the environment terminates on (computed here without the
training-time recovery suppression); SR fails a clip on any failed frame, and on the Fall split
success means the clip ends with `recovery_hold_s` of tracking.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

from bwm.errors import BwmInputError
from bwm.eval import metrics as mt
from bwm.filter import R_SAFE
from bwm.motion.corpus import Corpus

RECOVERY_HOLD_S = 2.0  # our choice: Fall SR needs at least 2 s of tracking at the end


@dataclass(frozen=True, kw_only=True)
class EvalCfg:
    """How a split is evaluated."""

    r_safe: float = R_SAFE  # paper 4.1: evaluated at the deployment radius
    """Safety radius of the BWM's filter (inf: filter off)."""
    batch_envs: int = 8
    """Clips rolled out together in one environment batch."""
    workers: int = 2
    """Processes (each with its own MuJoCo environment batch)."""
    recovery_hold_s: float = RECOVERY_HOLD_S
    """Fall split: tracking needed at the end of a clip to count as recovered."""
    seed: int = 0
    """Seed of the fallen poses."""
    backend: Literal["local", "ray"] = "local"
    """A local process pool, or the same chunks as Ray tasks (`RAY_ADDRESS` names a cluster;
    local Ray when unset; needs the `ray` extra)."""

    def __post_init__(self) -> None:
        if self.batch_envs < 1 or self.workers < 1:
            raise ValueError("batch_envs and workers must be >= 1")


def _record(env, info: dict, fired, m2) -> dict[str, torch.Tensor]:
    from bwm.env.terminations import deviation_terms

    robot, ref = env.robot_state(), env.reference_state()
    no_gate = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
    dev = deviation_terms(robot, ref, env.idx, env.cfg.terminations, no_gate)
    keys = (
        "robot_body_pos_w",
        "ref_body_pos_w",
        "robot_root_pos_w",
        "ref_root_pos_w",
        "robot_root_lin_vel_w",
        "ref_root_lin_vel_w",
        "robot_joint_pos",
    )
    row = {k: info[k].detach().cpu() for k in keys}
    row.update(failed=torch.stack(list(dev.values())).any(0).cpu(), fired=fired.cpu(), m2=m2.cpu())
    return row


def rollout_batch(env, policy, clip_ids: torch.Tensor, fallen: bool) -> dict[str, torch.Tensor]:
    """Play clips `clip_ids` (B <= env.num_envs) from frame 0 to their ends.

    Returns (B, T, ...) arrays stacked over steps plus `valid` (B, T).
    """
    n = len(clip_ids)
    ids = torch.arange(n)
    obs = env.set_motion(ids, clip_ids, torch.zeros(n, dtype=torch.long), fallen)
    policy.reset(torch.ones(env.num_envs, dtype=torch.bool))
    lengths = env.lib.clip_len[clip_ids].cpu()
    rows = []
    for _ in range(int(lengths.max()) - 1):
        action, fired, m2 = policy.act(obs)
        obs, _, _, info = env.step(action)
        rows.append(_record(env, info, fired, m2))
    data = {k: torch.stack([r[k][:n] for r in rows], 1) for k in rows[0]}
    data["valid"] = torch.arange(len(rows))[None] < (lengths - 1)[:, None]
    return data


def score(data: dict[str, torch.Tensor], fallen: bool, hold_frames: int) -> list[dict]:
    """Per-clip metrics from a `rollout_batch` result."""
    v = data["valid"]
    res = {
        "mpkpe_mm": mt.mpkpe_mm(data["robot_body_pos_w"], data["ref_body_pos_w"], v),
        "r_mpkpe_mm": mt.root_relative_mpkpe_mm(
            data["robot_body_pos_w"], data["ref_body_pos_w"], v
        ),
        "root_pos_mm": mt.root_pos_mm(data["robot_root_pos_w"], data["ref_root_pos_w"], v),
        "root_vel_mm_s": mt.root_vel_mm_s(
            data["robot_root_lin_vel_w"], data["ref_root_lin_vel_w"], v
        ),
        "jerk_rad_s3": mt.jerk_rad_s3(data["robot_joint_pos"], v),
        "success": (
            mt.recovered(data["failed"], v, hold_frames)
            if fallen
            else mt.success(data["failed"], v)
        ).float(),
        "fire_rate": mt.masked_time_mean(data["fired"].float(), v),
        "frames": v.sum(1).float(),
    }
    return [{k: float(t[i]) for k, t in res.items()} for i in range(v.shape[0])]


def _evaluate_chunk(args) -> list[dict]:
    checkpoint, corpus, clip_names, fallen, cfg, threads = args
    from bwm.env.config import eval_cfg
    from bwm.env.env import TrackingEnv
    from bwm.eval.policy import load_eval_policy

    torch.set_num_threads(threads)
    env_cfg = eval_cfg()
    env = TrackingEnv(env_cfg, corpus, min(cfg.batch_envs, len(clip_names)), seed=cfg.seed)
    policy = load_eval_policy(checkpoint, env.num_envs, cfg.r_safe)
    names = [c.name for c in corpus.clips]
    hold = round(cfg.recovery_hold_s / env_cfg.scene.control_dt_s)
    rows = []
    for start in range(0, len(clip_names), env.num_envs):
        chunk = clip_names[start : start + env.num_envs]
        ids = torch.tensor([names.index(c) for c in chunk])
        for name, row in zip(
            chunk, score(rollout_batch(env, policy, ids, fallen), fallen, hold), strict=True
        ):
            rows.append({"clip": name, "policy": policy.name, **row})
    return rows


def evaluate(checkpoint: Path, corpus: Corpus, fallen: bool, cfg: EvalCfg) -> list[dict]:
    """Score every clip of `corpus`; clips are spread over `cfg.workers` processes."""
    by_length = sorted(corpus.clips, key=lambda c: -c.num_frames)
    workers = max(1, min(cfg.workers, math.ceil(len(by_length) / cfg.batch_envs)))
    chunks = [[c.name for c in by_length[w::workers]] for w in range(workers)]
    # One torch thread per worker: the batched policy step on a few envs is latency-bound and
    # a second thread only contends with the simulator (measured: 5x slower with 2).
    args = [(checkpoint, corpus, ch, fallen, cfg, 1) for ch in chunks]
    if cfg.backend == "ray":
        return _on_ray(args, workers)
    _check_checkpoint(checkpoint)
    if workers == 1:
        return _evaluate_chunk(args[0])
    # spawn, not fork: a forked child inherits torch's OpenMP pool mid-state and can hang.
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return [row for rows in pool.map(_evaluate_chunk, args) for row in rows]


def _check_checkpoint(checkpoint: Path) -> None:
    """Refuse a bad checkpoint here, in one line, before any worker starts."""
    from bwm.checkpoint import load_network

    load_network(checkpoint)


def _on_ray(args: list[tuple], workers: int) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise BwmInputError(
            "--backend ray", "Ray is not installed", "pip install 'bwm[ray]'"
        ) from None
    _check_checkpoint(args[0][0])
    if not ray.is_initialized():
        cluster = os.environ.get("RAY_ADDRESS")
        ray.init(address=cluster, include_dashboard=False, num_cpus=None if cluster else workers)
    remote = ray.remote(num_cpus=1)(_evaluate_chunk)
    return [row for rows in ray.get([remote.remote(a) for a in args]) for row in rows]
