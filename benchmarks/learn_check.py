"""Does training learn? BWM and MLP baseline on one short real clip, CPU backend, 2 threads.

Prints the curve and writes it to OUT/<policy>/curve.csv: the mean tracking return of the
episodes that finished in each iteration (the sum over the episode of the Table 2 tracking terms,
as rsl_rl's "Mean reward" sums the reward), the mean tracking reward per step, and the mean
finished-episode length. The check compares the last tenth of iterations with the first: the
tracking return at least 1.5x and longer episodes. The per-step reward's ratio is printed too;
it understates learning, since a fresh episode starts on the reference and a longer one drifts.
Defaults: 20 minutes per policy, 128 envs, the PPO defaults (4 minibatches), randomization on,
fallen starts off. Usage:

    .venv/bin/python benchmarks/learn_check.py [--minutes 20] [--policies bwm,mlp]
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import dataclasses
import time
from pathlib import Path

from bwm.env.config import EnvCfg
from bwm.env.env import TrackingEnv
from bwm.model.config import MODEL_PRESETS
from bwm.motion.corpus import Corpus
from bwm.motion.samples import fetch_samples
from bwm.train.config import PPOCfg, TrainCfg
from bwm.train.run import build_runner


def one_clip_corpus(name: str) -> Corpus:
    samples = fetch_samples()
    clip = samples.clip(name)
    abs_clip = dataclasses.replace(clip, motion=str(samples.path(clip.motion)))
    return Corpus(root=samples.root, robot=samples.robot, clips=(abs_clip,))


def tenth_means(values: list[float]) -> tuple[float, float]:
    k = max(1, len(values) // 10)
    return sum(values[:k]) / k, sum(values[-k:]) / k


def run(policy: str, minutes: float, args) -> dict:
    cfg = TrainCfg(
        policy=policy,
        num_envs=args.num_envs,
        iterations=10**6,
        seed=args.seed,
        out_dir=Path(args.out) / policy,
        save_interval=10**6,
        progress=False,
        model=dataclasses.replace(
            MODEL_PRESETS[args.model](), init_action_log_std=args.init_log_std
        ),
        # Few environments make noisy minibatches: fewer, larger ones keep the KL-adapted step
        # from being spent on noise.
        ppo=dataclasses.replace(
            PPOCfg(), num_minibatches=args.num_minibatches, desired_kl=args.desired_kl
        ),
    )
    env_cfg = EnvCfg()
    # Fallen starts run to the clip's end with gated rewards: a check of tracking leaves them
    # out by default, or their rare, long episodes dominate the mean episode length.
    env_cfg = dataclasses.replace(
        env_cfg, fallen=dataclasses.replace(env_cfg.fallen, fraction=args.fallen_fraction)
    )
    env = TrackingEnv(env_cfg, one_clip_corpus(args.clip), cfg.num_envs, seed=cfg.seed)
    runner = build_runner(cfg, env=env)
    deadline = time.monotonic() + 60 * minutes
    returns, rewards, lengths = [], [], []
    while time.monotonic() < deadline and runner.iteration < args.max_iterations:
        stats = runner.iterate()
        returns.append(stats.get("episode/tracking_return", float("nan")))
        rewards.append(stats.get("reward/tracking", stats["reward/total"]))
        lengths.append(stats.get("episode/length", float("nan")))
        if runner.iteration % args.print_every == 0:
            print(
                f"{policy} it {runner.iteration:4d}  return {returns[-1]:.3f}  "
                f"reward/step {rewards[-1]:.4f}  "
                f"episode length {lengths[-1]:6.1f}  value loss {stats['loss/value']:.4f}  "
                f"kl {stats['ppo/kl']:.4f}  lr {stats['ppo/learning_rate']:.1e}  "
                f"{stats['perf/iteration_s']:.1f} s/it",
                flush=True,
            )
    runner.save(cfg.out_dir / "final.pt")
    rows = "".join(
        f"{i + 1},{g:.6f},{r:.6f},{n:.2f}\n"
        for i, (g, r, n) in enumerate(zip(returns, rewards, lengths, strict=True))
    )
    (cfg.out_dir / "curve.csv").write_text(
        "iteration,tracking_return,tracking_reward_per_step,episode_length\n" + rows
    )
    out = {"policy": policy, "iterations": runner.iteration}
    for name, curve in (("return", returns), ("reward", rewards), ("length", lengths)):
        first, last = tenth_means([x for x in curve if x == x] or [float("nan")])
        out.update({f"{name}_first": first, f"{name}_last": last, f"{name}_ratio": last / first})
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--policies", default="bwm,mlp")
    p.add_argument("--minutes", type=float, default=20.0)
    p.add_argument("--max-iterations", type=int, default=10**6)
    p.add_argument("--num-envs", type=int, default=128)
    p.add_argument("--clip", default="walk_forward_loop_002__A022")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model", default="cpu-small", choices=sorted(MODEL_PRESETS))
    # BeyondMimic starts at std 1 and trains for 30k iterations of 4096 envs; a CPU check has
    # minutes, so exploration starts narrower (std 0.37 in action units, about 0.2 rad on legs).
    p.add_argument("--init-log-std", type=float, default=-1.0)
    p.add_argument("--num-minibatches", type=int, default=4)
    p.add_argument("--fallen-fraction", type=float, default=0.0)
    p.add_argument("--desired-kl", type=float, default=PPOCfg().desired_kl)
    p.add_argument("--print-every", type=int, default=5)
    p.add_argument("--out", default="runs/learn_check")
    args = p.parse_args()
    results = [run(name, args.minutes, args) for name in args.policies.split(",")]
    print("\nfirst tenth of iterations -> last tenth (ratio)")
    for r in results:
        meets = r["return_ratio"] >= 1.5 and r["length_ratio"] > 1
        print(
            f"{r['policy']}, {r['iterations']} iterations: tracking return "
            f"{r['return_first']:.3f} -> {r['return_last']:.3f} ({r['return_ratio']:.2f}x), "
            f"tracking reward per step {r['reward_first']:.4f} -> {r['reward_last']:.4f} "
            f"({r['reward_ratio']:.2f}x), episode length {r['length_first']:.1f} -> "
            f"{r['length_last']:.1f} ({r['length_ratio']:.2f}x); "
            f"{'meets' if meets else 'misses'} the target (return >= 1.5x, longer episodes)"
        )


if __name__ == "__main__":
    main()
