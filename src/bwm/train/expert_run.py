"""`run_expert`: the environment, expert, teacher and runner an `ExpertCfg` describes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from bwm.train.expert_config import ExpertCfg
from bwm.train.expert_runner import ExpertRunner


def _corpus(path: Path | None):
    from bwm.motion.corpus import load_corpus

    if path is not None:
        return load_corpus(path)
    from bwm.motion.samples import fetch_samples

    return fetch_samples()


def make_expert_env(xcfg: ExpertCfg, corpus, *, validation: bool = False, num_envs=None):
    """The training `ExpertEnv` (every speed copy), or the validation one (speed 1, eval)."""
    from bwm.env.config import eval_cfg
    from bwm.env.expert_env import ExpertEnv, speed_copies
    from bwm.robots import get_robot

    cfg = xcfg.train
    robot = get_robot(cfg.robot)
    speeds = (1.0,) if validation else xcfg.path.speeds
    specs, clip_speeds = speed_copies(corpus, robot.joint_names, speeds)
    env_cfg = cfg.phase_env(1)
    return ExpertEnv(
        eval_cfg(env_cfg) if validation else env_cfg,
        xcfg.path,
        specs,
        clip_speeds=clip_speeds,
        num_envs=num_envs or (len(specs) if validation else cfg.num_envs),
        sim=cfg.sim,
        device=cfg.device,
        seed=cfg.seed,
        robot=robot,
    )


def build_expert(xcfg: ExpertCfg, critic_dim: int):
    """The `ExpertActorCritic` of the run's sizes (untrained), on its device."""
    from bwm.observations import FRAME_DIM
    from bwm.train.expert_policy import ExpertActorCritic

    m, cfg = xcfg.train.model, xcfg.train
    policy = ExpertActorCritic(
        FRAME_DIM,
        m.state_dim,
        m.action_dim,
        critic_dim,
        xcfg.path.privileged_dim,
        cfg.mlp_hidden,
        m,
    )
    return policy.to(cfg.device)


def build_expert_runner(xcfg: ExpertCfg, resume: Path | None = None, writer=None) -> ExpertRunner:
    """Everything but the loop: a fresh run (from `xcfg.student`) or `resume`'s continuation."""
    from bwm.train.expert_policy import warm_start

    cfg = xcfg.train
    torch.manual_seed(cfg.seed)
    env = make_expert_env(xcfg, _corpus(cfg.corpus))
    obs = env.reset()
    policy = build_expert(xcfg, obs["critic"].shape[-1])
    teacher = None
    if xcfg.anchor.enabled:
        from bwm.eval.peers import get_peer

        teacher = get_peer(xcfg.anchor.teacher, env.num_envs)
    val = xcfg.validation
    make_val, names = None, None
    if val.manifest is not None:
        val_corpus = _corpus(val.manifest)
        names = [c.name for c in val_corpus.clips if not c.terrain]
        make_val = lambda: make_expert_env(xcfg, val_corpus, validation=True)  # noqa: E731
    runner = ExpertRunner(
        xcfg,
        env,
        policy,
        teacher=teacher,
        validation_env=make_val,
        validation_names=names,
        obs=obs,
        writer=writer,
    )
    if resume is not None:
        runner.resume(resume)
    elif xcfg.student is not None:
        warm_start(policy, xcfg.student)
        if cfg.init_action_std is not None:
            with torch.no_grad():
                policy.log_std.fill_(float(torch.tensor(cfg.init_action_std).log()))
    return runner


def expert_cfg_from_checkpoint(path: Path) -> ExpertCfg:
    """The `ExpertCfg` a run's checkpoint stores."""
    from bwm.checkpoint import load_checkpoint

    return load_checkpoint(path, keys=("expert_cfg",))["expert_cfg"]


def load_expert(path: Path, device: str = "cpu"):
    """(the trained `ExpertActorCritic`, its `ExpertCfg`) of an expert run's checkpoint.

    What a later distillation into the deployable student loads as its teacher: its actor
    needs `obs["privileged"]`, which `ExpertEnv` provides.
    """
    from bwm.checkpoint import load_checkpoint

    ck = load_checkpoint(path, device, ("policy", "expert_cfg"))
    xcfg = ck["expert_cfg"]
    policy = build_expert(xcfg, ck["policy"]["critic.normalizer.mean"].shape[0]).to(device)
    policy.load_state_dict(ck["policy"])
    return policy.eval(), xcfg


def run_expert(
    xcfg: ExpertCfg, resume: Path | None = None, iterations: int | None = None
) -> ExpertRunner:
    """Train (or continue `resume`, its own configuration kept) up to `iterations` in total."""
    if resume is not None:
        stored = expert_cfg_from_checkpoint(resume)
        xcfg = stored.with_out_dir(Path(resume).parent)
    if iterations is not None:
        xcfg = dataclasses.replace(
            xcfg, train=dataclasses.replace(xcfg.train, iterations=iterations)
        )
    torch.set_num_threads(xcfg.train.num_threads)
    from torch.utils.tensorboard import SummaryWriter

    xcfg.train.out_dir.mkdir(parents=True, exist_ok=True)
    writer = SummaryWriter(str(xcfg.train.out_dir / "tb"))
    runner = build_expert_runner(xcfg, resume, writer)
    try:
        runner.learn(_progress(runner))
    finally:
        writer.close()
    return runner


def _progress(runner: ExpertRunner):
    every = 10

    def show(iteration: int, stats: dict[str, float]) -> None:
        if iteration % every:
            return
        print(
            f"it {iteration} samples {runner.samples} wall {runner.elapsed_s():.0f}s "
            f"reward {stats.get('reward/total', float('nan')):.4f} "
            f"len {stats.get('episode/length', float('nan')):.1f} "
            f"train_path {stats['expert/train_path_error_m']:.3f} m "
            f"sps {stats.get('perf/policy_steps_per_s', 0):.0f}",
            flush=True,
        )

    return show
