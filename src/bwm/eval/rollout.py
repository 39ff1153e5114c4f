"""Full-length sim-to-sim rollouts and the per-clip scores of paper 4.1.

Every clip is played to its end whatever happens (no terminations, no resets), with the
root-translation block zero, no noise and no randomization. The environment is built by a
higher layer (`bwm.cli.eval` builds the tracking environment with its evaluation config and
physics profile) and reaches this module as a factory; rollouts talk to it only through the
small `EvalEnv` protocol. Every clip is judged by each criterion (`CRITERIA`): bwm's deviation
criterion of `bwm.eval.metrics` (`success`) and the published ones of `bwm.eval.criteria`
(`success_sonic`, `success_humanoid_gpt`); SR fails a clip on any failed frame, and on the
Fall split success means the last `recovery_hold_s` pass. On the OOD split `success` is
survival: never down and never frozen while the plausible reference moves.
"""

from __future__ import annotations

import math
import warnings
import zlib
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import torch
from torch import Tensor

from bwm.eval import criteria as cr
from bwm.eval import metrics as mt
from bwm.eval.config import CRITERIA, EvalCfg, success_key
from bwm.eval.ood import plausible_body_pos_w, require_plausible
from bwm.eval.policy import EvalActor
from bwm.motion.corpus import Corpus
from bwm.parallel import process_pool, ray_remote
from bwm.robots.model import RobotModel
from bwm.state import BodyIndex


class EvalEnv(Protocol):
    """What a rollout needs of a batched tracking environment (`TrackingEnv` is one)."""

    num_envs: int
    robot: Any
    """The embodiment (`bwm.robots.Robot`): tracked and end-effector body names."""
    lib: Any
    """The motion library: `clip_len` (num_clips,) frames per clip."""
    sim: Any
    """The simulator: `set_external_wrench` for pushes."""
    scene_info: Any
    """`bwm.sim.SceneInfo`: physics step, decimation, body ids."""

    def set_motion(
        self, env_ids: Tensor, clip_ids: Tensor, start_frames: Tensor, fallen: Tensor | bool
    ) -> Any:
        """Play clips from frames in envs (optionally from fallen poses); the observation."""

    def step(self, action: Tensor) -> tuple[Any, Tensor, Tensor, dict]:
        """One control period; (observation, reward, done, info).

        info["frame"] (N,) is each env's reference frame within its clip.
        """

    def robot_state(self) -> Any:
        """The robot on the tracked bodies (a `TrackState`)."""

    def reference_state(self) -> Any:
        """The reference at each env's current frame (a `TrackState`)."""


EnvFactory = Callable[[Corpus, int], EvalEnv]
"""(corpus, num_envs) -> environment; must be picklable for the worker processes."""
ActorFactory = Callable[[int], EvalActor]
"""num_envs -> policy; must be picklable for the worker processes."""


def control_dt_s(env: EvalEnv) -> float:
    """Seconds per environment step."""
    return float(env.scene_info.timestep_s * env.scene_info.decimation)


def _record(robot, ref, info: dict, torso: int, fired: Tensor, m2: Tensor, n: int) -> dict:
    r = robot.root_index
    return {
        "robot_body_pos_w": robot.body_pos_w[:n].cpu(),
        "ref_body_pos_w": ref.body_pos_w[:n].cpu(),
        "robot_root_mat_w": robot.body_mat_w[:n, r].cpu(),
        "ref_root_mat_w": ref.body_mat_w[:n, r].cpu(),
        "robot_torso_mat_w": robot.body_mat_w[:n, torso].cpu(),
        "ref_torso_mat_w": ref.body_mat_w[:n, torso].cpu(),
        "robot_root_lin_vel_w": robot.body_lin_vel_w[:n, r].cpu(),
        "ref_root_lin_vel_w": ref.body_lin_vel_w[:n, r].cpu(),
        "robot_joint_pos": robot.joint_pos[:n].cpu(),
        "ref_frame": info["frame"][:n].cpu(),
        "fired": fired[:n].cpu(),
        "m2": m2[:n].cpu(),
    }


def push_schedule(steps: int, dt_s: float, cfg: EvalCfg, seed: int) -> Tensor:
    """Horizontal pelvis force per step (steps, 3) in N: pushes at random times and angles."""
    gen = torch.Generator().manual_seed(seed)
    force = torch.zeros(steps, 3)
    lo, hi = cfg.push_interval_s
    width = max(1, round(cfg.push_duration_s / dt_s))
    t = lo + (hi - lo) * float(torch.rand(1, generator=gen))
    while round(t / dt_s) < steps:
        k = round(t / dt_s)
        angle = 2 * math.pi * float(torch.rand(1, generator=gen))
        f_lo, f_hi = cfg.push_force_n
        mag = f_lo + (f_hi - f_lo) * float(torch.rand(1, generator=gen))
        force[k : k + width, 0] = mag * math.cos(angle)
        force[k : k + width, 1] = mag * math.sin(angle)
        t += lo + (hi - lo) * float(torch.rand(1, generator=gen))
    return force


def rollout_batch(
    env: EvalEnv,
    policy: EvalActor,
    clip_ids: Tensor,
    fallen: bool,
    pushes: Tensor | None = None,
) -> dict[str, Tensor]:
    """Play clips `clip_ids` (B <= env.num_envs) from frame 0 to their ends.

    Args:
        env: The environment.
        policy: Acts on the observation and on the robot's and reference's state.
        clip_ids: Clip per rollout (B,).
        fallen: Start from fallen poses (Fall split).
        pushes: Pelvis force (B, T, 3) in N per step, or None.

    Returns:
        (B, T, ...) arrays stacked over steps plus `valid` (B, T).
    """
    n = len(clip_ids)
    ids = torch.arange(n)
    obs = env.set_motion(ids, clip_ids, torch.zeros(n, dtype=torch.long), fallen)
    policy.reset(torch.ones(env.num_envs, dtype=torch.bool))
    lengths = env.lib.clip_len[clip_ids].cpu()
    pelvis = torch.as_tensor(env.scene_info.body_ids((env.robot.root_body,)))
    torso = BodyIndex.of(env.robot).torso
    rows = []
    robot, ref = env.robot_state(), env.reference_state()
    for k in range(int(lengths.max()) - 1):
        if pushes is not None:
            force = torch.zeros(env.num_envs, 1, 3)
            force[:n, 0] = pushes[:, k]
            env.sim.set_external_wrench(
                torch.arange(env.num_envs), pelvis, force, torch.zeros_like(force)
            )
        action, fired, m2 = policy.act(obs, robot, ref)
        obs, _, _, info = env.step(action)
        robot, ref = env.robot_state(), env.reference_state()
        rows.append(_record(robot, ref, info, torso, fired, m2, n))
    if pushes is not None:  # the wrench persists in the simulator: leave none behind
        zero = torch.zeros(env.num_envs, 1, 3)
        env.sim.set_external_wrench(torch.arange(env.num_envs), pelvis, zero, zero)
    data = {k: torch.stack([r[k] for r in rows], 1) for k in rows[0]}
    data["valid"] = torch.arange(len(rows))[None] < (lengths - 1)[:, None]
    return data


def judge(
    data: dict[str, Tensor],
    split: str,
    cfg: EvalCfg,
    bodies: BodyIndex,
    dt_s: float,
    since: Tensor | None = None,
) -> dict[str, dict[str, Tensor]]:
    """Per-frame failures (B, T) of every criterion in `CRITERIA`, and on OOD of survival.

    On the OOD split `data` must hold `plausible_body_pos_w` (B, T, K, 3), the plausible
    reference the freeze test compares with. `since` is the Fall split's recovery start.
    """
    out = {
        "bwm": mt.frame_failures(data, cfg, bodies, split == "terrain", dt_s, since),
        "sonic": cr.sonic_failures(data, bodies, cfg.sonic),
        "humanoid-gpt": cr.humanoid_gpt_failures(data, bodies, cfg.humanoid_gpt),
    }
    if split == "ood":
        frozen = cr.frozen_frames(data["robot_body_pos_w"], data["plausible_body_pos_w"], cfg, dt_s)
        out["ood"] = {"down": out["bwm"]["down"], "frozen": frozen}
    return out


def score(
    data: dict[str, Tensor], split: str, cfg: EvalCfg, bodies: BodyIndex, dt_s: float
) -> list[dict]:
    """Per-clip metrics and every criterion's verdict from a `rollout_batch` result.

    MPKPE (`mpkpe_mm`) is about each side's root (paper 4.1: root position carries no meaning
    on flat ground); the world-frame one is `mpkpe_w_mm`. On OOD both are against the
    plausible reference and `mpkpe_given_mm` is against the reference as given. `success` is
    bwm's verdict (OOD: survival), `success_sonic` and `success_humanoid_gpt` the published
    criteria's; `fell` is the absolute fall (`bwm.eval.criteria.fell_frames`). `dt_s` is the
    environment's control period (`control_dt_s`): windows, hold times and jerk are in its
    frames.
    """
    v = data["valid"]
    hold = round(cfg.recovery_hold_s / dt_s)
    since = mt.recovery_start(v, hold) if split == "fall" else None
    verdicts = judge(data, split, cfg, bodies, dt_s, since)
    judged = v
    if since is not None:
        judged = v & (torch.arange(v.shape[1])[None] >= since[:, None])

    def passed(terms: dict[str, Tensor]) -> Tensor:
        failed = mt.any_failure(terms)
        return (
            mt.recovered(failed, v, hold) if since is not None else mt.success(failed, v)
        ).float()

    ours = "ood" if split == "ood" else "bwm"
    term, frame = mt.first_failure(verdicts[ours], judged)
    bp, fp, root = data["robot_body_pos_w"], data["ref_body_pos_w"], bodies.root
    target = data["plausible_body_pos_w"] if split == "ood" else fp
    res = {
        "mpkpe_mm": mt.root_relative_mpkpe_mm(bp, target, v, root),
        "mpkpe_w_mm": mt.mpkpe_mm(bp, target, v),
        "root_pos_mm": mt.root_pos_mm(bp[:, :, root], fp[:, :, root], v),
        "root_vel_mm_s": mt.root_vel_mm_s(
            data["robot_root_lin_vel_w"], data["ref_root_lin_vel_w"], v
        ),
        "jerk_rad_s3": mt.jerk_rad_s3(data["robot_joint_pos"], v, dt_s),
        **{success_key(c): passed(verdicts[ours if c == "bwm" else c]) for c in CRITERIA},
        "fell": (verdicts["bwm"]["down"] & v).any(1).float(),
        "fire_rate": mt.masked_time_mean(data["fired"].float(), v),
        "frames": v.sum(1).float(),
    }
    if split == "ood":
        res["mpkpe_given_mm"] = mt.root_relative_mpkpe_mm(bp, fp, v, root)
        res["frozen"] = (verdicts["ood"]["frozen"] & v).any(1).float()
    names = list(verdicts[ours])
    rows = []
    for i in range(v.shape[0]):
        row: dict = {k: float(x[i]) for k, x in res.items()}
        bad = int(term[i]) >= 0
        row["failed_term"] = names[int(term[i])] if bad else None
        row["failed_at_s"] = round(float(frame[i] + 1) * dt_s, 3) if bad else None
        rows.append(row)
    return rows


def _plausible(positions: list[Tensor], frames: Tensor) -> Tensor:
    """Plausible-reference keypoints (B, T, K, 3) at the recorded reference frames (B, T)."""
    return torch.stack([p[frames[i].clamp(0, len(p) - 1)] for i, p in enumerate(positions)])


def _evaluate_chunk(args) -> list[dict]:
    make_env, make_policy, corpus, items, split, cfg, threads, perturb = args
    torch.set_num_threads(threads)
    env = make_env(corpus, min(cfg.batch_envs, len(items)))
    policy = make_policy(env.num_envs)
    names = [c.name for c in corpus.clips]
    bodies, dt = BodyIndex.of(env.robot), control_dt_s(env)
    plausible: dict[str, Tensor] = {}
    if split == "ood":
        rm = RobotModel.build(env.robot)
        for name in {c for c, _ in items}:
            pos = plausible_body_pos_w(corpus.path(corpus.clip(name).motion), rm)
            plausible[name] = torch.as_tensor(pos, dtype=torch.float32)
    rows = []
    for start in range(0, len(items), env.num_envs):
        chunk = items[start : start + env.num_envs]
        ids = torch.tensor([names.index(c) for c, _ in chunk])
        pushes = None
        if perturb:
            steps = int(env.lib.clip_len[ids].max()) - 1
            pushes = torch.stack(
                [push_schedule(steps, dt, cfg, _push_seed(cfg, c, s)) for c, s in chunk]
            )
        data = rollout_batch(env, policy, ids, split == "fall", pushes)
        if plausible:
            data["plausible_body_pos_w"] = _plausible(
                [plausible[c] for c, _ in chunk], data["ref_frame"]
            )
        for (name, seed), row in zip(chunk, score(data, split, cfg, bodies, dt), strict=True):
            extra = {"push_seed": seed} if perturb else {}
            rows.append({"clip": name, "policy": policy.name, **extra, **row})
    return rows


def _push_seed(cfg: EvalCfg, clip: str, k: int) -> int:
    return (cfg.seed * 1_000_003 + zlib.crc32(clip.encode()) * 31 + k) % (2**63)


def evaluate(
    make_env: EnvFactory,
    make_policy: ActorFactory,
    corpus: Corpus,
    split: str,
    cfg: EvalCfg,
    perturb: bool = False,
) -> list[dict]:
    """Score every clip of `corpus` as split `split`; clips spread over `cfg.workers` processes.

    With `perturb` each clip is played `cfg.push_seeds` times under random pelvis pushes.
    """
    playable = tuple(c for c in corpus.clips if not c.terrain or c.terrain.endswith(".json"))
    if len(playable) < len(corpus.clips):
        left = sorted({c.name for c in corpus.clips} - {c.name for c in playable})
        warnings.warn(f"clips with non-box terrain cannot be evaluated: {left}", stacklevel=2)
    # The environment is built on exactly these clips, so its clip ids are their positions.
    corpus = replace(corpus, clips=playable)
    if split == "ood":  # refused here, before any worker is started
        for c in corpus.clips:
            require_plausible(corpus.path(c.motion))
    by_length = sorted(corpus.clips, key=lambda c: -c.num_frames)
    seeds = range(cfg.push_seeds) if perturb else (None,)
    items = [(c.name, s) for c in by_length for s in seeds]
    workers = max(1, min(cfg.workers, math.ceil(len(items) / cfg.batch_envs)))
    chunks = [items[w::workers] for w in range(workers)]
    # One torch thread per worker: the batched policy step on a few envs is latency-bound and
    # a second thread only contends with the simulator (measured: 5x slower with 2).
    args = [(make_env, make_policy, corpus, ch, split, cfg, 1, perturb) for ch in chunks]
    if cfg.backend == "ray":
        return _on_ray(args, workers)
    if workers == 1:
        return _evaluate_chunk(args[0])
    # A fresh interpreter per worker: a forked child inherits torch's OpenMP pool mid-state.
    with process_pool(workers) as pool:
        return [row for rows in pool.map(_evaluate_chunk, args) for row in rows]


def _on_ray(args: list[tuple], workers: int) -> list[dict]:
    remote = ray_remote(_evaluate_chunk, workers)  # says how to install Ray when it is absent
    import ray

    return [row for rows in ray.get([remote.remote(a) for a in args]) for row in rows]
