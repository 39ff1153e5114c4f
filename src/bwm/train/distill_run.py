"""`run_distillation`: the corpus, environment, teachers, student and runner of a run."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from bwm.checkpoint import load_checkpoint
from bwm.train.distill import DistillRunner, Teacher, score_teachers
from bwm.train.distill_config import DistillCfg
from bwm.train.factory import build_policy
from bwm.train.run import learn_to_end, record_of


def load_teachers(names: tuple[str, ...], num_envs: int) -> list[Teacher]:
    """The peer policies called `names`, each acting for `num_envs` environments."""
    from bwm.eval.peers import get_peer

    return [get_peer(name, num_envs) for name in names]


def _env(dcfg: DistillCfg):
    from bwm.env.config import EnvCfg
    from bwm.env.env import TrackingEnv
    from bwm.motion.corpus import load_corpus

    if dcfg.corpus is not None:
        corpus = load_corpus(dcfg.corpus)
    else:
        from bwm.eval.splits import sample_training_split

        corpus = sample_training_split()  # never a clip the default splits hold out
    env = TrackingEnv(
        EnvCfg(), corpus, dcfg.num_envs, sim=dcfg.sim, device=dcfg.device, seed=dcfg.seed
    )
    return env, corpus


def choose_teachers(
    dcfg: DistillCfg, env, teachers: list[Teacher]
) -> tuple[Tensor | None, Tensor | None]:
    """Per clip the teacher with the higher tracking reward: (choice (C,), scores (C, K)).

    On a resume both come from the checkpoint; with one teacher there is nothing to choose.
    """
    if dcfg.resume is not None:
        ck = load_checkpoint(dcfg.resume)
        return ck.get("teacher_choice"), ck.get("teacher_scores")
    if len(teachers) == 1:
        return None, None
    steps = round(dcfg.score_s / env.cfg.scene.control_dt_s)
    scores = score_teachers(env, teachers, steps)
    return scores.argmax(1), scores


def build_distill_runner(
    dcfg: DistillCfg, env=None, teachers: list[Teacher] | None = None
) -> DistillRunner:
    """Everything but the loop; `env` and `teachers` may be given (tests, benchmarks)."""
    torch.manual_seed(dcfg.seed)
    corpus = None
    if env is None:
        env, corpus = _env(dcfg)
    if teachers is None:
        teachers = load_teachers(dcfg.teachers, dcfg.num_envs)
    choice, scores = choose_teachers(dcfg, env, teachers)
    obs = env.reset()
    critic = obs.critic if hasattr(obs, "critic") else obs["critic"]
    policy = build_policy(dcfg.train_cfg(), critic.shape[-1])
    from torch.utils.tensorboard import SummaryWriter

    runner = DistillRunner(
        dcfg,
        env,
        policy,
        teachers,
        choice,
        scores,
        corpus_hash=corpus.digest() if corpus is not None else "",
        training_clips=record_of(corpus) if corpus is not None else None,
        writer=SummaryWriter(str(dcfg.out_dir / "tb")),
        obs=obs,
    )
    if dcfg.resume is not None:
        runner.resume(dcfg.resume)
    elif dcfg.init_from is not None:
        runner.init_from(dcfg.init_from)
    return runner


def _progress(dcfg: DistillCfg):
    if not dcfg.progress:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=dcfg.iterations, desc="distill", unit="it", dynamic_ncols=True)

    def update(iteration: int, stats: dict[str, float]) -> None:
        bar.n = iteration
        bar.set_postfix(
            mse=f"{stats['loss/action_mse']:.3f}",
            beta=f"{stats['distill/beta']:.2f}",
            track=f"{stats.get('reward/tracking', float('nan')):.3f}",
            len=f"{stats.get('episode/length', float('nan')):.0f}",
            sps=f"{stats['perf/policy_steps_per_s']:.0f}",
            refresh=False,
        )
        bar.refresh()

    return update, bar


def run_distillation(dcfg: DistillCfg, env=None, teachers=None) -> tuple[DistillRunner, Path]:
    """Distil to `dcfg.iterations`; return the runner and the final checkpoint's path."""
    torch.set_num_threads(dcfg.num_threads)
    runner = build_distill_runner(dcfg, env, teachers)
    learn_to_end(runner, *_progress(dcfg))
    return runner, dcfg.out_dir / "latest.pt"


SHIPPED_KEYS = (
    "policy",
    "train_cfg",
    "train_cfg_dict",
    "distill_cfg",
    "iteration",
    "samples",
    "history",
    "teacher_names",
    "teacher_choice",
    "teacher_scores",
    "corpus_hash",
    "training_clips",
    "code_version",
)
"""What a shipped student keeps of its run's checkpoint: enough for every loader and for
`bwm train --init-from`, and its history for the model card; not the optimiser, episodes or
random streams of the run (a resume needs the full checkpoint)."""


def ship_checkpoint(path: Path, out: Path, half: bool = False) -> Path:
    """Write the student of checkpoint `path` to `out` with only `SHIPPED_KEYS`.

    With `half`, the learned float32 weights are stored as float16 (loading copies them back
    into float32 modules); the normalizers' running statistics keep their precision (a count
    of samples overflows float16).
    """
    from bwm.checkpoint import save_checkpoint

    ck = load_checkpoint(path)
    shipped = {k: ck[k] for k in SHIPPED_KEYS if k in ck}
    if half:
        shipped["policy"] = {k: _half(k, v) for k, v in shipped["policy"].items()}
    return save_checkpoint(out, shipped)


def _half(name: str, value: torch.Tensor) -> torch.Tensor:
    module = name.rsplit(".", 2)[-2] if "." in name else ""
    if value.dtype != torch.float32 or module.endswith("normalizer"):
        return value
    return value.to(torch.float16)
