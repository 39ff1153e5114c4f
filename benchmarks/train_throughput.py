"""Where a CPU training iteration goes: environment, rollout, update, whole loop.

Prints env-only stepping, the rollout with the policy step, the update's seconds and achieved
GFLOP/s next to this machine's dense matmul GFLOP/s (measured here, same threads), the whole
loop's env-steps/s, peak memory, and the stored KV prefix per environment.

Env-only stepping (zero actions) and the rollout are timed in turn, each from fresh episodes;
the rollout's share is the median of the per-iteration ratios (adjacent phases, so a machine
whose speed drifts does not bias it), printed next to the ratio of the two medians. Usage:

    .venv/bin/python benchmarks/train_throughput.py [--num-envs 64] [--iterations 5]
    .venv/bin/python benchmarks/train_throughput.py --sim warp --device cuda --num-envs 4096

The corpus is `--corpus`, else the sample clips when they are on this machine, else
`--synthetic` kinematic clips made here (a machine with no network and no samples).
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import resource
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from bwm.motion.corpus import load_corpus
from bwm.motion.motion import Motion
from bwm.motion.samples import samples_manifest
from bwm.robots import get_robot
from bwm.train.config import TrainCfg
from bwm.train.rollout import as_obs_dict
from bwm.train.run import build_runner


def synthetic_clips(count: int = 4, seconds: float = 10.0) -> list[Motion]:
    """Kinematic clips on the G1: default pose, joints swinging, root turning and walking."""
    robot, fps = get_robot("g1"), 50.0
    t = np.arange(round(seconds * fps)) / fps
    clips = []
    for k in range(count):
        phase = np.arange(robot.num_joints) + k
        joints = robot.default_joint_pos_rad + 0.2 * np.sin(2 * np.pi * 0.7 * t[:, None] + phase)
        yaw = (0.2 + 0.1 * k) * t
        quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
        pos = np.stack([0.3 * t, 0.05 * k * t, robot.default_root_height_m + 0 * t], axis=1)
        clips.append(
            Motion(
                name=f"synthetic_{k}",
                fps=fps,
                root_pos_w=pos,
                root_quat_w=quat,
                joint_pos=joints,
                joint_names=robot.joint_names,
                source="synthetic",
            )
        )
    return clips


def corpus_of(path: Path | None, synthetic: bool):
    """The corpus to time on, and its name for the printout."""
    if path is None and not synthetic and samples_manifest().is_file():
        path = samples_manifest()
    if path is None:
        return synthetic_clips(), "synthetic clips"
    return load_corpus(path), str(path)


def clock(device: torch.device) -> float:
    """Wall time after the device has finished the work queued so far."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()


def matmul_gflops(device: torch.device, n: int, repeats: int = 20) -> float:
    """Dense float32 (n, n) matmul rate on `device` (the update's dtype)."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    a @ b
    times = []
    for _ in range(repeats):
        t = clock(device)
        a @ b
        times.append(clock(device) - t)
    return 2 * n**3 / statistics.median(times) / 1e9


def update_flops(runner, seg) -> float:
    """FLOPs of one full update (all epochs and minibatches), counted on one minibatch."""
    ppo = runner.cfg.ppo
    ids = torch.arange(seg.data["reward"].shape[0] // ppo.num_minibatches)
    data, prefix = seg.select(ids)
    with FlopCounterMode(display=False) as counter:
        ev = runner.policy.evaluate(data, prefix)
        (ev.log_prob.mean() + ev.value.mean() + runner.policy.aux_loss(ev.aux)).backward()
    runner.policy.zero_grad(set_to_none=True)
    return counter.get_total_flops() * ppo.num_minibatches * ppo.num_epochs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--policy", default="bwm")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--sim", default="mujoco", choices=("mujoco", "warp"))
    p.add_argument("--device", default="cpu", help="cpu, or cuda for the warp backend on a GPU")
    p.add_argument("--corpus", type=Path, default=None, help="corpus manifest")
    p.add_argument("--synthetic", action="store_true", help="time on synthetic clips")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = TrainCfg(
        policy=args.policy,
        num_envs=args.num_envs,
        iterations=10**6,
        out_dir=Path("runs/throughput"),
        save_interval=10**6,
        progress=False,
        num_threads=args.threads,
        sim=args.sim,
        device=args.device,
    )
    corpus, corpus_name = corpus_of(args.corpus, args.synthetic)
    runner = build_runner(cfg, corpus=corpus)
    steps = cfg.ppo.num_steps_per_env * cfg.num_envs
    device = torch.device(args.device)
    peak = matmul_gflops(device, 1024 if device.type == "cpu" else 8192)  # GPUs need size

    def step_env(actions) -> float:
        runner.obs = as_obs_dict(runner.env.reset())  # each phase starts from fresh episodes
        t = clock(device)
        for action in actions:
            runner.env.step(action)
        return clock(device) - t

    zero = [torch.zeros(cfg.num_envs, cfg.model.action_dim, device=device)]
    zero *= cfg.ppo.num_steps_per_env
    seg = runner.collect()  # warm-up
    times = {k: [] for k in ("env", "rollout", "update", "loop")}
    for _ in range(args.iterations):
        torch.set_num_threads(cfg.rollout_torch_threads)
        times["env"].append(step_env(zero))
        runner.obs = as_obs_dict(runner.env.reset())
        torch.set_num_threads(args.threads)
        t = clock(device)
        seg = runner.collect()
        times["rollout"].append(clock(device) - t)
        t = clock(device)
        runner.update(seg)
        times["update"].append(clock(device) - t)
        t = clock(device)
        runner.iterate()
        times["loop"].append(clock(device) - t)
    sps = {k: steps / statistics.median(v) for k, v in times.items()}
    ratio = statistics.median(e / r for e, r in zip(times["env"], times["rollout"], strict=True))
    flops = update_flops(runner, seg)
    upd = statistics.median(times["update"])
    print(
        f"policy {args.policy}, {cfg.num_envs} envs, {cfg.ppo.num_steps_per_env} steps, "
        f"{args.threads} threads, medians of {args.iterations}, {args.sim} on {args.device}, "
        f"{corpus_name}"
    )
    print(f"env only:                  {sps['env']:8.0f} env-steps/s")
    print(
        f"rollout with policy:       {sps['rollout']:8.0f} env-steps/s  ({ratio:.0%} of env: "
        f"median of per-iteration ratios; ratio of the medians {sps['rollout'] / sps['env']:.0%})"
    )
    print(
        f"update:                    {upd:8.2f} s/iteration, {flops / upd / 1e9:.1f} GFLOP/s "
        f"({flops / upd / 1e9 / peak:.0%} of the {peak:.1f} GFLOP/s matmul peak)"
    )
    print(f"whole loop:                {sps['loop']:8.0f} env-steps/s")
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(f"peak memory:               {peak_gb:.2f} GB")
    if device.type == "cuda":
        gpu_gb = torch.cuda.max_memory_allocated(device) / 1e9
        print(f"peak GPU memory:           {gpu_gb:.2f} GB (torch's allocator)")
    if seg.prefix is not None:
        per_env = seg.prefix.nbytes() / cfg.num_envs
        print(
            f"KV prefix per env:         {per_env / 1e3:.0f} kB (x 4096 envs = "
            f"{4096 * per_env / 1e9:.2f} GB)"
        )


if __name__ == "__main__":
    main()
