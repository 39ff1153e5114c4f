"""Latency and throughput of the deployed control step (paper 3.4) on one CPU thread.

Full paper configuration, untrained weights (timing does not depend on them), torch.inference_mode.
Prints figures and the targets of issue 3; asserts nothing about timing.

    .venv/bin/python benchmarks/policy_step.py [--quick]
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch
import tyro

from bwm.controller import Controller
from bwm.filter import R_SAFE, retract
from bwm.model import BehaviorWorldModel, ModelCfg, bwm_paper


@dataclass(frozen=True, kw_only=True)
class Args:
    """Benchmark options."""

    quick: bool = False
    """Short run (a smoke test of the script); the figures are noisier."""


@dataclass(frozen=True)
class Counts:
    warmup: int
    steps: int
    recompute_steps: int
    batch_steps: int


def percentiles_ms(samples_s: list[float]) -> tuple[float, float]:
    ordered = sorted(samples_s)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return 1e3 * statistics.median(ordered), 1e3 * p99


def time_calls(fn: Callable[[int], object], warmup: int, steps: int) -> list[float]:
    for i in range(warmup):
        fn(i)
    samples = []
    for i in range(steps):
        t0 = time.perf_counter()
        fn(warmup + i)
        samples.append(time.perf_counter() - t0)
    return samples


def random_inputs(cfg: ModelCfg, batch: int, n: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    gen = torch.Generator().manual_seed(0)
    return [
        (
            torch.randn(batch, cfg.window_dim, generator=gen),
            torch.randn(batch, cfg.state_dim, generator=gen),
        )
        for _ in range(n)
    ]


def bench_cached_step(model: BehaviorWorldModel, n: Counts) -> list[float]:
    ctl = Controller(model, R_SAFE, 1)
    frames = random_inputs(model.cfg, 1, 64)
    return time_calls(lambda i: ctl.step(*frames[i % 64]), n.warmup, n.steps)


def bench_filter(model: BehaviorWorldModel, n: Counts) -> tuple[list[float], float]:
    ctl = Controller(model, R_SAFE, 1)
    window, state = random_inputs(model.cfg, 1, 1)[0]
    out = ctl.step(window, state).out
    z = model.encode(window)
    fired = []

    def run(_: int) -> None:
        fired.append(retract(z, out.weights, out.mu, out.log_sigma, R_SAFE).fired)

    samples = time_calls(run, n.warmup, n.steps)
    return samples, torch.cat(fired).float().mean().item()


def recompute_step(model: BehaviorWorldModel) -> Callable[[int], object]:
    """The same step without a cache: recompute the whole 187-frame receptive field."""
    cfg = model.cfg
    span = cfg.receptive_field
    gen = torch.Generator().manual_seed(1)
    hist = {
        "s": torch.randn(1, span, cfg.state_dim, generator=gen),
        "a": torch.randn(1, span, cfg.action_dim, generator=gen),
        "z": torch.randn(1, span, cfg.latent_dim, generator=gen),
    }
    start = torch.zeros(1, span, dtype=torch.bool)
    hist["g"] = model.forward_sequence(hist["s"], hist["a"], hist["z"], start)
    frames = random_inputs(cfg, 1, 64)

    def run(i: int) -> None:
        window, s = frames[i % 64]
        g = hist["g"]
        z_raw = model.encode(window)
        z = retract(z_raw, g.weights[:, -1], g.mu[:, -1], g.log_sigma[:, -1], R_SAFE).z
        hist["s"] = torch.cat((hist["s"][:, 1:], s[:, None]), dim=1)
        hist["a"] = torch.cat((hist["a"][:, 1:], g.action_mean[:, -1:]), dim=1)
        hist["z"] = torch.cat((hist["z"][:, 1:], z[:, None]), dim=1)
        hist["g"] = model.forward_sequence(hist["s"], hist["a"], hist["z"], start)

    return run


def bench_recompute_vs_cache(model: BehaviorWorldModel, n: Counts) -> tuple[list, list]:
    """Alternate the two so that both see the same load on a shared host."""
    recompute = recompute_step(model)
    ctl = Controller(model, R_SAFE, 1)
    frames = random_inputs(model.cfg, 1, 64)
    cached: list[float] = []

    def pair(i: int) -> None:
        t0 = time.perf_counter()
        ctl.step(*frames[i % 64])
        cached.append(time.perf_counter() - t0)
        recompute(i)

    paired = time_calls(pair, min(n.warmup, 5), n.recompute_steps)
    cached = cached[-n.recompute_steps :]
    return [p - c for p, c in zip(paired, cached, strict=True)], cached


def bench_throughput(model: BehaviorWorldModel, num_envs: int, n: Counts) -> float:
    ctl = Controller(model, R_SAFE, num_envs)
    frames = random_inputs(model.cfg, num_envs, 2)
    samples = time_calls(lambda i: ctl.step(*frames[i % 2]), 1, n.batch_steps)
    return num_envs / statistics.median(samples)


def report(figures: dict[str, float], quick: bool) -> None:
    f = figures
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"torch {torch.__version__}, 1 CPU thread, paper config, {'quick' if quick else 'full'} run"
    )
    print(f"load average before the run: {f['load']:.2f}; after: {load} (the host is shared)")
    rows = [
        ("deployed step, 1 env, KV cache", f["step_p50"], f["step_p99"], "p99 < 5 ms"),
        (f"filter alone (fired {f['fire_rate']:.0%})", f["filt_p50"], f["filt_p99"], "< 0.1 ms"),
        ("step without cache (187 frames)", f["rec_p50"], f["rec_p99"], ""),
    ]
    for name, p50, p99, target in rows:
        print(f"{name:34s} p50 {p50:8.3f} ms   p99 {p99:8.3f} ms   {target}")
    ratio = f["rec_p50"] / f["pair_step_p50"]
    print(f"{'cache speed-up (p50, interleaved)':34s} {ratio:8.1f} x   (target >= 10 x)")
    print(f"{'throughput, 64 envs':34s} {f['tput64']:8.0f} env-steps/s")
    print(f"{'throughput, 4096 envs':34s} {f['tput4096']:8.0f} env-steps/s")
    kib = f["cache_bytes"] / 2**10
    print(f"{'KV cache per env':34s} {f['cache_bytes']:8.0f} bytes ({kib:.1f} KiB)")


def main() -> None:
    args = tyro.cli(Args)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    n = Counts(20, 100, 10, 2) if args.quick else Counts(100, 500, 60, 5)
    model = BehaviorWorldModel(bwm_paper()).eval()
    figures = {"load": os.getloadavg()[0]}
    with torch.inference_mode():
        figures["step_p50"], figures["step_p99"] = percentiles_ms(bench_cached_step(model, n))
        filt, figures["fire_rate"] = bench_filter(model, n)
        figures["filt_p50"], figures["filt_p99"] = percentiles_ms(filt)
        recompute, cached = bench_recompute_vs_cache(model, n)
        figures["rec_p50"], figures["rec_p99"] = percentiles_ms(recompute)
        figures["pair_step_p50"] = percentiles_ms(cached)[0]
        figures["tput64"] = bench_throughput(model, 64, n)
        figures["tput4096"] = bench_throughput(model, 4096, n)
        figures["cache_bytes"] = model.empty_cache(1).nbytes()
    report(figures, args.quick)


if __name__ == "__main__":
    main()
