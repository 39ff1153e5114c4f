"""Env-steps/s of the full TrackingEnv vs bare MuJoCo stepping (same model, same threads).

    .venv/bin/python benchmarks/env_step.py [--num-envs 64] [--threads 2]

The full environment (observations, rewards, terminations, randomization events, resets) runs
with zero actions; every control step's complete MuJoCo state (`mjSTATE_INTEGRATION`: physics,
controls, mocap boxes, applied forces, warmstart) is recorded before the step. The bare run then
replays exactly those states: for each control step it restores them (untimed) and times only
`mj_step(m, d, 4)` per env over the same thread pool, one barrier per control step as any policy
loop needs. Both sides therefore simulate the same contacts and solver work, and the ratio is
the share of time the environment spends stepping physics. Target: env >= 70% of bare.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from bwm.env.config import EnvCfg
from bwm.env.env import TrackingEnv
from bwm.motion.motion import Motion
from bwm.robots import get_robot

STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _motion(robot, seconds: float = 10.0) -> Motion:
    t = np.arange(int(seconds * 50)) / 50.0
    wave = 0.1 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.arange(29))
    root = np.stack([0.2 * t, 0 * t, robot.default_root_height_m + 0 * t], -1)
    quat = np.tile([1.0, 0, 0, 0], (len(t), 1))
    return Motion(
        name="bench",
        fps=50.0,
        root_pos_w=root,
        root_quat_w=quat,
        joint_pos=robot.default_joint_pos_rad + wave,
        joint_names=robot.joint_names,
        source="benchmark",
    )


def _snapshot(sim) -> np.ndarray:
    """Every env's integration state, (N, size)."""
    size = mujoco.mj_stateSize(sim.models[0], STATE)
    out = np.empty((sim.num_envs, size))
    for i, (m, d) in enumerate(zip(sim.models, sim.datas, strict=True)):
        mujoco.mj_getState(m, d, out[i], STATE)
    return out


def _run_env(env, steps: int) -> tuple[float, float, list[np.ndarray]]:
    """Wall and CPU seconds of `steps` env steps, and the state before each physics step.

    The snapshots are benchmark bookkeeping: their time is taken out of the env's.
    """
    sim, log, spent = env.sim, [], [0.0, 0.0]
    inner = sim.step

    def recording_step(targets):
        t0, c0 = time.perf_counter(), time.process_time()
        log.append(_snapshot(sim))
        spent[0] += time.perf_counter() - t0
        spent[1] += time.process_time() - c0
        inner(targets)

    sim.step = recording_step
    action = torch.zeros(env.num_envs, env.robot.num_joints)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(action)
    wall, cpu = time.perf_counter() - t0 - spent[0], time.process_time() - c0 - spent[1]
    sim.step = inner
    return wall, cpu, log


def _run_bare(sim, log: list[np.ndarray], pool: ThreadPoolExecutor) -> tuple[float, float]:
    """Wall and CPU seconds of stepping each logged state for one control step."""

    def chunk(envs):
        for i in envs:
            mujoco.mj_step(sim.models[i], sim.datas[i], 4)

    wall = cpu = 0.0
    for states in log:
        for i, (m, d) in enumerate(zip(sim.models, sim.datas, strict=True)):
            mujoco.mj_setState(m, d, states[i], STATE)
        t0, c0 = time.perf_counter(), time.process_time()
        for f in [pool.submit(chunk, c) for c in sim._chunks]:
            f.result()
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
    return wall, cpu


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch intra-op threads; 1 leaves the cores to the MuJoCo workers",
    )
    a = p.parse_args()
    torch.set_num_threads(a.torch_threads)
    robot = get_robot("g1")
    env = TrackingEnv(EnvCfg(num_threads=a.threads), [_motion(robot)], a.num_envs, seed=0)
    pool = ThreadPoolExecutor(a.threads)
    res = {"env": [], "bare": []}
    for _ in range(a.repeats):
        env.reset()
        env_wall, env_cpu, log = _run_env(env, a.steps)
        res["env"].append((env_wall, env_cpu))
        res["bare"].append(_run_bare(env.sim, log, pool))
    n = a.num_envs * a.steps
    wall = {k: np.median([w for w, _ in v]) for k, v in res.items()}
    cpu = {k: np.median([c for _, c in v]) for k, v in res.items()}
    print(f"envs={a.num_envs} threads={a.threads} control steps={a.steps} x {a.repeats} (median)")
    print(
        f"full TrackingEnv (mujoco backend): {n / wall['env']:7.0f} env-steps/s"
        f"  ({1e3 * cpu['env'] / a.steps:.1f} ms CPU per step)"
    )
    print(
        f"bare mj_step x4, same states     : {n / wall['bare']:7.0f} env-steps/s"
        f"  ({1e3 * cpu['bare'] / a.steps:.1f} ms CPU per step)"
    )
    print(
        f"ratio env / bare (wall)          : {100 * wall['bare'] / wall['env']:7.1f} %"
        "  (target >= 70 %)"
    )
    # CPU time is less sensitive than wall time to other processes on a shared machine.
    print(f"ratio env / bare (CPU time)      : {100 * cpu['bare'] / cpu['env']:7.1f} %")
    env.close()
    pool.shutdown()


if __name__ == "__main__":
    main()
