"""`run_training`: build the corpus, environment, policy and runner a `TrainCfg` describes."""

from __future__ import annotations

from pathlib import Path

import torch

from bwm.motion.corpus import Corpus, load_corpus
from bwm.train import distributed as dist
from bwm.train.config import TrainCfg
from bwm.train.factory import build_policy
from bwm.train.runner import Runner


def _corpus(cfg: TrainCfg) -> Corpus:
    if cfg.corpus is not None:
        return load_corpus(cfg.corpus)
    from bwm.motion.samples import fetch_samples

    return fetch_samples()


def _progress(cfg: TrainCfg):
    if not cfg.progress or dist.rank() != 0:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=cfg.iterations, desc="train", unit="it", dynamic_ncols=True)

    def update(iteration: int, stats: dict[str, float]) -> None:
        bar.n = iteration
        episode = {  # rsl_rl's mean reward (a finished episode's return) and length
            k: f"{stats[f'episode/{k}']:.2f}"
            for k in ("return", "length")
            if f"episode/{k}" in stats
        }
        bar.set_postfix(
            reward=f"{stats['reward/total']:.3f}",
            **episode,
            sps=f"{stats['perf/policy_steps_per_s']:.0f}",
            refresh=False,
        )
        bar.refresh()

    return update, bar


def network_of(cfg: TrainCfg, path: Path) -> TrainCfg:
    """`cfg` with the network settings of checkpoint `path` (what its weights were made by)."""
    from dataclasses import replace

    from bwm.checkpoint import load_checkpoint

    made = load_checkpoint(path)["train_cfg"]
    return replace(cfg, policy=made.policy, model=made.model, mlp_hidden=made.mlp_hidden)


def build_runner(cfg: TrainCfg, env=None, corpus: Corpus | None = None) -> Runner:
    """Everything but the loop; `env` may be given (tests, evaluation tools)."""
    torch.manual_seed(cfg.seed)
    if cfg.init_from is not None:
        cfg = network_of(cfg, cfg.init_from)
    corpus = corpus if corpus is not None or env is not None else _corpus(cfg)
    if env is None:
        from bwm.env.config import EnvCfg
        from bwm.env.env import TrackingEnv

        env = TrackingEnv(
            EnvCfg(),
            corpus,
            cfg.num_envs,
            sim=cfg.sim,
            device=cfg.device,
            seed=cfg.seed + 1000 * dist.rank(),
        )
    obs = env.reset()
    policy = build_policy(
        cfg, obs.critic.shape[-1] if hasattr(obs, "critic") else obs["critic"].shape[-1]
    )
    writer = None
    if dist.rank() == 0:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(cfg.out_dir / "tb"))
    runner = Runner(
        cfg, env, policy, corpus_hash=corpus.digest() if corpus else "", writer=writer, obs=obs
    )
    if cfg.resume is not None:
        runner.resume(cfg.resume)
    elif cfg.init_from is not None:
        runner.init_from(cfg.init_from)
    return runner


def run_training(cfg: TrainCfg, env=None) -> tuple[Runner, Path]:
    """Train to `cfg.iterations`; return the runner and the final checkpoint's path."""
    torch.set_num_threads(cfg.num_threads)
    dist.init_from_env(cfg.device)
    runner = build_runner(cfg, env)
    update, bar = _progress(cfg)
    try:
        runner.learn(update)
    finally:
        if bar is not None:
            bar.close()
        if runner.writer is not None:
            runner.writer.close()
    return runner, cfg.out_dir / "latest.pt"
