"""Cost of the peer policies per control step: one batched ONNX call versus B calls of batch 1.

holosoma's networks declare batch 1; the adapter renames the batch axis so one call serves all
environments. This prints, for several batch sizes B, the median time of the network alone
(batched session, and the declared batch-1 session called B times) and of a whole `act` (the
observation builder included), one thread, with their ratio. Needs `bwm data peers`.
Asserts nothing about timing.

    python benchmarks/peers.py [--quick]
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import torch
import tyro

from bwm.eval.peers.files import LOCO_PPO, WBT_PPO, peer_path
from bwm.eval.peers.holosoma_wbt import HolosomaWbt
from bwm.eval.peers.runtime import BatchedOnnx
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.tmath import quat_to_mat


@dataclass(frozen=True, kw_only=True)
class Args:
    """Benchmark options."""

    quick: bool = False
    """Fewer repeats (a smoke test of the script); the figures are noisier."""


def median_s(fn, repeats: int, *args) -> float:
    """Median seconds of `fn(*args)` over `repeats` calls after one warm-up call."""
    fn(*args)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def loop_repeats(repeats: int, b: int) -> int:
    """Fewer repeats for the slow looped variant at large B."""
    return max(3, repeats // max(1, b // 8))


def fake_state(robot, b: int) -> tuple[SimpleNamespace, SimpleNamespace]:
    """A plausible robot/reference state of B envs (timing does not depend on the values)."""
    q = torch.nn.functional.normalize(torch.randn(b, len(robot.tracked_bodies), 4), dim=-1)

    def one() -> SimpleNamespace:
        return SimpleNamespace(
            body_pos_w=torch.randn(b, q.shape[1], 3),
            body_quat_w=q,
            body_mat_w=quat_to_mat(q),
            body_lin_vel_w=torch.randn(b, q.shape[1], 3),
            body_ang_vel_w=torch.randn(b, q.shape[1], 3),
            joint_pos=torch.randn(b, robot.num_joints),
            joint_vel=torch.randn(b, robot.num_joints),
            root_index=robot.tracked_bodies.index(robot.root_body),
        )

    return one(), one()


BATCHES = (1, 8, 64, 256)


def network_rows(robot, repeats: int) -> list[list]:
    """Network alone: batched session vs the declared batch-1 session called B times."""
    rows = []
    for label, file, inputs in (
        ("wbt", WBT_PPO, {"obs": 154, "time_step": 1}),
        ("loco", LOCO_PPO, {"actor_obs": 100}),
    ):
        path = peer_path(file)
        batched, single = BatchedOnnx(path), BatchedOnnx(path, dynamic_batch=False)
        out = [batched.output_names[0]]
        for b in BATCHES:
            feed = {k: np.random.randn(b, d).astype(np.float32) for k, d in inputs.items()}
            t_b = median_s(batched.run, repeats, out, feed)
            t_l = median_s(single.run, loop_repeats(repeats, b), out, feed)
            rows.append([label, b, f"{1e3 * t_b:.3f}", f"{1e3 * t_l:.3f}", f"{t_l / t_b:.1f}"])
    return rows


def act_rows(robot, repeats: int) -> list[list]:
    """A whole `act` of the tracker (observation builder and network), batched vs looped."""
    rows = []
    for b in BATCHES:
        robot_s, ref_s = fake_state(robot, b)
        obs = SimpleNamespace(
            prev_action=torch.zeros(b, 29), episode_start=torch.zeros(b, dtype=torch.bool)
        )
        t_b, t_l = (
            median_s(
                HolosomaWbt(robot, b, dynamic_batch=dyn).act,
                loop_repeats(repeats, b),
                obs,
                robot_s,
                ref_s,
            )
            for dyn in (True, False)
        )
        rows.append(
            [b, f"{1e3 * t_b:.3f}", f"{1e3 * t_l:.3f}", f"{t_l / t_b:.1f}", f"{1e6 * t_b / b:.1f}"]
        )
    return rows


def main(args: Args) -> None:
    torch.set_num_threads(1)
    repeats = 20 if args.quick else 200
    robot = get_robot("g1")
    print("network alone, ms per step (median), one thread")
    print(
        markdown_table(
            ["peer", "B", "batched", "B x batch 1", "ratio"], network_rows(robot, repeats)
        )
    )
    print("\nholosoma-wbt act() (observation + network), ms per step (median)")
    print(
        markdown_table(["B", "batched", "looped", "ratio", "us per env"], act_rows(robot, repeats))
    )
    print(f"\nload average {os.getloadavg()[0]:.1f} (other processes change these figures)")


if __name__ == "__main__":
    main(tyro.cli(Args))
