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
    from bwm.eval.splits import sample_training_split

    return sample_training_split()  # never a clip the default splits hold out


def record_of(corpus) -> dict | None:
    """The training record (`bwm.motion.fingerprint`) of a `Corpus` or a list of Motions."""
    from bwm.motion import fingerprint as fp
    from bwm.motion.motion import Motion

    if isinstance(corpus, Corpus):
        return fp.training_record(corpus)
    if isinstance(corpus, list | tuple) and corpus and all(isinstance(m, Motion) for m in corpus):
        return fp.record_from_prints(fp.clip_print(m, m.name, m.name) for m in corpus)
    return None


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


def cfg_from_checkpoint(path: Path) -> TrainCfg:
    """The run configuration a checkpoint stores (as a dataclass or as plain data).

    Raises:
        BwmInputError: When the file is no checkpoint, or its configuration is unreadable.
    """
    from bwm.checkpoint import load_checkpoint
    from bwm.errors import BwmInputError
    from bwm.run_config import from_plain

    stored = load_checkpoint(path)["train_cfg"]
    try:
        return from_plain(TrainCfg, stored)
    except (TypeError, ValueError) as exc:
        raise BwmInputError(
            path, f"its run configuration does not fit this code ({exc})", "retrain or upgrade"
        ) from None


def make_env(cfg: TrainCfg, corpus, phase: int = 1, ceiling_rad: float | None = None):
    """The `TrackingEnv` of schedule `phase` that `cfg` describes (not reset).

    `ceiling_rad` is the fallen curriculum's ceiling to start from (default: the curriculum's
    first). Evaluation and export rebuild the same scene from a checkpoint's `cfg`.
    """
    from bwm.env.env import TrackingEnv
    from bwm.train.schedule import FallenCurriculum

    env = TrackingEnv(
        cfg.phase_env(phase),
        corpus,
        cfg.phase_num_envs(phase),
        sim=cfg.sim,
        device=cfg.device,
        seed=cfg.seed + 1000 * dist.rank() + 100 * (phase - 1),
        robot=cfg.robot,
    )
    if ceiling_rad is None:
        ceiling_rad = FallenCurriculum(
            cfg.curriculum, cfg.env.fallen.max_inclination_rad
        ).ceiling_rad
    env.set_fallen_curriculum(ceiling_rad)
    return env


def build_runner(cfg: TrainCfg, env=None, corpus=None) -> Runner:
    """Everything but the loop; `env` may be given (tests, evaluation tools).

    `corpus` is a `Corpus` or a list of Motions / ClipSpecs (default: `cfg.corpus`). With the
    schedule on and no `env` given, the runner rebuilds the env at the switch.
    """
    torch.manual_seed(cfg.seed)
    if cfg.init_from is not None:
        cfg = network_of(cfg, cfg.init_from)
    corpus = corpus if corpus is not None or env is not None else _corpus(cfg)
    phases = None
    if env is None:
        env = make_env(cfg, corpus)
        phases = lambda phase, ceiling: make_env(cfg, corpus, phase, ceiling)  # noqa: E731
    obs = env.reset()
    policy = build_policy(
        cfg, obs.critic.shape[-1] if hasattr(obs, "critic") else obs["critic"].shape[-1]
    )
    writer = None
    if dist.rank() == 0:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(cfg.out_dir / "tb"))
    runner = Runner(
        cfg,
        env,
        policy,
        corpus_hash=corpus.digest() if hasattr(corpus, "digest") else "",
        training_clips=record_of(corpus),
        writer=writer,
        obs=obs,
        make_env=phases,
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
    learn_to_end(runner, *_progress(cfg))
    return runner, cfg.out_dir / "latest.pt"


def learn_to_end(runner, update, bar) -> None:
    """`runner.learn(update)`, then close the progress bar and the log writer whatever happens."""
    try:
        runner.learn(update)
    finally:
        if bar is not None:
            bar.close()
        if runner.writer is not None:
            runner.writer.close()
