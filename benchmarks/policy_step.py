"""Latency and throughput of the deployed control step (paper 3.4) on one CPU thread.

Full paper configuration, untrained weights (timing does not depend on them), torch.inference_mode.
Prints figures and their targets (deployment budget); asserts nothing about timing.

    .venv/bin/python benchmarks/policy_step.py [--quick]
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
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


def bench_cached_step(model: BehaviorWorldModel, n: Counts, compile: bool = False) -> list[float]:
    ctl = Controller(model, R_SAFE, 1, compile=compile)
    ctl.warm_up()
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


def recompute_step(model: BehaviorWorldModel, compile: bool) -> Callable[[int], object]:
    """The same step without a cache: recompute the whole 187-frame receptive field."""
    cfg = model.cfg
    sequence = torch.compile(model.forward_sequence, dynamic=False) if compile else None
    sequence = sequence or model.forward_sequence
    span = cfg.receptive_field
    gen = torch.Generator().manual_seed(1)
    hist = {
        "s": torch.randn(1, span, cfg.state_dim, generator=gen),
        "a": torch.randn(1, span, cfg.action_dim, generator=gen),
        "z": torch.randn(1, span, cfg.latent_dim, generator=gen),
    }
    start = torch.zeros(1, span, dtype=torch.bool)
    hist["g"] = sequence(hist["s"], hist["a"], hist["z"], start)
    frames = random_inputs(cfg, 1, 64)

    def run(i: int) -> None:
        window, s = frames[i % 64]
        g = hist["g"]
        z_raw = model.encode(window)
        z = retract(z_raw, g.weights[:, -1], g.mu[:, -1], g.log_sigma[:, -1], R_SAFE).z
        hist["s"] = torch.cat((hist["s"][:, 1:], s[:, None]), dim=1)
        hist["a"] = torch.cat((hist["a"][:, 1:], g.action_mean[:, -1:]), dim=1)
        hist["z"] = torch.cat((hist["z"][:, 1:], z[:, None]), dim=1)
        hist["g"] = sequence(hist["s"], hist["a"], hist["z"], start)

    return run


def bench_recompute_vs_cache(
    model: BehaviorWorldModel, n: Counts, compile: bool = False
) -> tuple[list, list]:
    """Alternate the two so that both see the same load on a shared host."""
    recompute = recompute_step(model, compile)
    ctl = Controller(model, R_SAFE, 1, compile=compile)
    ctl.warm_up()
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


def ort_session(path: Path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def onnx_cached_step(model: BehaviorWorldModel, tmp: Path) -> Callable[[int], object]:
    """The exported graph (what a robot-side runtime runs), state fed back by the host."""
    from bwm.deploy.export import INPUT_NAMES, OUTPUT_NAMES, example_inputs, export_onnx

    session = ort_session(export_onnx(model, tmp / "step.onnx", {}))
    feeds = dict(zip(INPUT_NAMES, (t.numpy() for t in example_inputs(model, 1)), strict=True))
    feeds["r_safe"][:] = R_SAFE
    frames = [(w.numpy(), s.numpy()) for w, s in random_inputs(model.cfg, 1, 64)]
    carried = [name for name in INPUT_NAMES if f"new_{name}" in OUTPUT_NAMES]

    def run(i: int) -> None:
        feeds["window"], feeds["state"] = frames[i % 64]
        out = dict(zip(OUTPUT_NAMES, session.run(None, feeds), strict=True))
        feeds.update({name: out[f"new_{name}"] for name in carried})
        feeds["prev_action"] = out["action"]
        feeds["has_mixture"][:] = True
        feeds["reset"][:] = False

    return run


class Recompute(torch.nn.Module):
    """E, the filter and the whole 187-frame receptive field, as one graph (no cache)."""

    def __init__(self, model: BehaviorWorldModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, window, s_hist, a_hist, z_hist, weights, mu, log_sigma):
        z = retract(self.model.encode(window), weights, mu, log_sigma, R_SAFE).z
        z_all = torch.cat((z_hist, z[:, None]), dim=1)
        start = torch.zeros(s_hist.shape[:2], dtype=torch.bool)
        g = self.model.forward_sequence(s_hist, a_hist, z_all, start)
        return g.action_mean[:, -1], g.weights[:, -1], g.mu[:, -1], g.log_sigma[:, -1], z


def onnx_recompute_step(model: BehaviorWorldModel, tmp: Path) -> Callable[[int], object]:
    """The same step without a cache under ONNX Runtime; the host shifts the histories."""
    cfg, span = model.cfg, model.cfg.receptive_field
    gen = torch.Generator().manual_seed(1)
    k, d = cfg.num_mixtures, cfg.latent_dim
    example = (
        torch.randn(1, cfg.window_dim, generator=gen),
        torch.randn(1, span, cfg.state_dim, generator=gen),
        torch.randn(1, span, cfg.action_dim, generator=gen),
        torch.randn(1, span - 1, d, generator=gen),
        torch.full((1, k), 1.0 / k),
        torch.zeros(1, k, d),
        torch.zeros(1, k, d),
    )
    with torch.no_grad():
        torch.onnx.export(Recompute(model).eval(), example, str(tmp / "rec.onnx"), dynamo=True)
    session = ort_session(tmp / "rec.onnx")
    names = [i.name for i in session.get_inputs()]
    hist = dict(zip(names, (t.numpy() for t in example), strict=True))
    frames = [(w.numpy(), s.numpy()) for w, s in random_inputs(cfg, 1, 64)]

    def run(i: int) -> None:
        window, state = frames[i % 64]
        hist[names[0]] = window
        hist[names[1]] = np.concatenate((hist[names[1]][:, 1:], state[:, None]), axis=1)
        action, w, m, ls, z = session.run(None, hist)
        hist[names[2]] = np.concatenate((hist[names[2]][:, 1:], action[:, None]), axis=1)
        hist[names[3]] = np.concatenate((hist[names[3]][:, 1:], z[:, None]), axis=1)
        hist[names[4]], hist[names[5]], hist[names[6]] = w, m, ls

    return run


def bench_onnx(model: BehaviorWorldModel, n: Counts) -> tuple[list, list, list] | None:
    """Cached step alone, then interleaved with the recompute (as for torch)."""
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        cached = onnx_cached_step(model, Path(tmp))
        recompute = onnx_recompute_step(model, Path(tmp))
    alone = time_calls(cached, n.warmup, n.steps)
    paired_cached: list[float] = []

    def pair(i: int) -> None:
        t0 = time.perf_counter()
        cached(i)
        paired_cached.append(time.perf_counter() - t0)
        recompute(i)

    paired = time_calls(pair, min(n.warmup, 5), n.recompute_steps)
    paired_cached = paired_cached[-n.recompute_steps :]
    rec = [p - c for p, c in zip(paired, paired_cached, strict=True)]
    return alone, rec, paired_cached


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
        ("  the same, torch.compile", f["cstep_p50"], f["cstep_p99"], "p99 < 5 ms"),
        (f"filter alone (fired {f['fire_rate']:.0%})", f["filt_p50"], f["filt_p99"], "< 0.1 ms"),
        ("step without cache (187 frames)", f["rec_p50"], f["rec_p99"], ""),
        ("  the same, torch.compile", f["crec_p50"], f["crec_p99"], ""),
    ]
    if "ort_p50" in f:
        rows.insert(2, ("exported step, ONNX Runtime", f["ort_p50"], f["ort_p99"], "p99 < 5 ms"))
        rows.append(("  the same, ONNX Runtime", f["orec_p50"], f["orec_p99"], ""))
    for name, p50, p99, target in rows:
        print(f"{name:34s} p50 {p50:8.3f} ms   p99 {p99:8.3f} ms   {target}")
    pairs = [("eager", "rec_p50", "pair_step_p50"), ("compiled", "crec_p50", "cpair_step_p50")]
    if "ort_p50" in f:
        pairs.append(("ONNX Runtime", "orec_p50", "opair_step_p50"))
    for name, rec, step in pairs:
        ratio = f[rec] / f[step]
        print(
            f"{'cache speed-up, ' + name:34s} {ratio:8.1f} x   (p50, interleaved; target >= 10 x)"
        )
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
        figures["cstep_p50"], figures["cstep_p99"] = percentiles_ms(
            bench_cached_step(model, n, compile=True)
        )
        recompute, cached = bench_recompute_vs_cache(model, n, compile=True)
        figures["crec_p50"], figures["crec_p99"] = percentiles_ms(recompute)
        figures["cpair_step_p50"] = percentiles_ms(cached)[0]
        figures["tput64"] = bench_throughput(model, 64, n)
        figures["tput4096"] = bench_throughput(model, 4096, n)
        figures["cache_bytes"] = model.empty_cache(1).nbytes()
    onnx = bench_onnx(model, n)
    if onnx is not None:
        figures["ort_p50"], figures["ort_p99"] = percentiles_ms(onnx[0])
        figures["orec_p50"], figures["orec_p99"] = percentiles_ms(onnx[1])
        figures["opair_step_p50"] = percentiles_ms(onnx[2])[0]
    report(figures, args.quick)


if __name__ == "__main__":
    main()
