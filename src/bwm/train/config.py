"""Training configuration: PPO, the auxiliary losses of Eq. (2), and the run itself.

`TrainCfg` is the one run configuration: robot, environment (scene, rewards, randomization,
sampling, fallen starts, observations), network, PPO, the 3.5 schedule and the runner. The
checkpoint stores it, and evaluation, export and the live loop rebuild the same scene and
environment from it. The network's interface sizes are derived from the environment and the
robot (`interface_sizes`) and checked against the network's at construction.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from bwm.env.config import EnvCfg
from bwm.model.config import ModelCfg
from bwm.observations import frame_dim, state_dim


@dataclass(frozen=True, kw_only=True)
class PPOCfg:
    """PPO with GAE and a KL-adaptive learning rate (the rsl_rl settings of BeyondMimic/mjlab)."""

    num_steps_per_env: int = 24  # BeyondMimic / mjlab tracking
    """Rollout segment length T per environment and iteration."""
    num_epochs: int = 5  # BeyondMimic / mjlab tracking
    """Passes over each rollout."""
    num_minibatches: int = 4  # BeyondMimic / mjlab tracking
    """Minibatches per epoch; split by environment, each holding whole segments."""
    clip_param: float = 0.2  # BeyondMimic / mjlab tracking
    """PPO ratio clip epsilon (also the value clip)."""
    gamma: float = 0.99  # BeyondMimic / mjlab tracking
    """Discount."""
    lam: float = 0.95  # BeyondMimic / mjlab tracking
    """GAE lambda."""
    entropy_coef: float = 0.005  # BeyondMimic / mjlab tracking
    """Entropy bonus weight."""
    value_loss_coef: float = 1.0  # rsl_rl default
    """Value loss weight."""
    learning_rate: float = 1e-3  # BeyondMimic / mjlab tracking
    """Initial Adam learning rate."""
    desired_kl: float | None = 0.01  # BeyondMimic / mjlab tracking
    """Target KL for the adaptive learning rate; None keeps the rate fixed."""
    lr_bounds: tuple[float, float] = (1e-5, 1e-2)  # rsl_rl
    """Range the adaptive learning rate stays in."""
    max_grad_norm: float = 1.0  # rsl_rl default
    """Gradient clipping norm."""

    def __post_init__(self) -> None:
        if self.num_steps_per_env < 1 or self.num_epochs < 1 or self.num_minibatches < 1:
            raise ValueError("steps per env, epochs and minibatches must be >= 1")
        if not 0 < self.gamma <= 1 or not 0 <= self.lam <= 1:
            raise ValueError("gamma must be in (0, 1] and lam in [0, 1]")
        if self.clip_param <= 0 or self.learning_rate <= 0:
            raise ValueError("clip_param and learning_rate must be positive")


@dataclass(frozen=True, kw_only=True)
class AuxLossCfg:
    """Weights of the world-model and reference terms of Eq. (2)."""

    recon: float = 0.01  # paper Eq. 2
    """Weight of L_recon (decoder reconstruction of the clean window)."""
    cycle: float = 1.0  # paper Eq. 2
    """Weight of L_cycle (re-encoded reconstruction vs the continuous latent)."""
    next_state: float = 0.01  # paper Eq. 2
    """Weight of |s_hat_{t+1} - s_{t+1}|^2."""
    gmm_nll: float = 0.005  # paper Eq. 2
    """Weight of -log G_t(z_{t+1})."""

    def __post_init__(self) -> None:
        if min(self.recon, self.cycle, self.next_state, self.gmm_nll) < 0:
            raise ValueError("auxiliary loss weights must be >= 0")


@dataclass(frozen=True, kw_only=True)
class ScheduleCfg:
    """The two-phase schedule of paper 3.5: flat ground first, then terrain and fallen starts.

    Phase 1 runs `TrainCfg.num_envs` envs on flat clips only, without fallen starts; phase 2
    rebuilds the environment with `phase2_num_envs` envs, the configured terrain ratio and
    fallen fraction. The switch happens at `switch_iteration`, or earlier once the mean
    tracking reward per step reaches `switch_tracking_reward`.
    """

    enabled: bool = False
    """Off: one phase with the environment as configured."""
    phase2_num_envs: int = 512  # paper 3.5: 512 envs with terrain and fallen starts
    """Environments per process in phase 2 (phase 1 uses `TrainCfg.num_envs`, paper 4096)."""
    switch_iteration: int = 5000
    """Phase 2 starts at this iteration at the latest (not given by the paper)."""
    switch_tracking_reward: float | None = None
    """Phase 2 starts once an iteration's mean tracking reward per step reaches this."""

    def __post_init__(self) -> None:
        if self.phase2_num_envs < 1 or self.switch_iteration < 0:
            raise ValueError(f"bad schedule: {self}")


@dataclass(frozen=True, kw_only=True)
class FallenCurriculumCfg:
    """Ceiling on the trunk inclination of fallen starts, raised as recoveries succeed (3.5)."""

    enabled: bool = True
    """Off: fallen starts use `env.fallen.max_inclination_rad` from the start."""
    start_rad: float = 0.5
    """First ceiling (our choice: tilted, not lying)."""
    step_rad: float = 0.2
    """Raise per promotion, up to `env.fallen.max_inclination_rad`."""
    window_iterations: int = 5
    """K: the recovery rate is measured over the fallen episodes of the last K iterations."""
    recovery_rate: float = 0.8
    """Promote when at least this share of those fallen episodes recovered (our choice)."""
    min_episodes: int = 8
    """Fewer fallen episodes in the window than this never promote."""

    def __post_init__(self) -> None:
        if self.start_rad < 0 or self.step_rad <= 0 or self.window_iterations < 1:
            raise ValueError(f"bad fallen curriculum: {self}")
        if not 0.0 < self.recovery_rate <= 1.0:
            raise ValueError(f"recovery_rate must be in (0, 1], got {self.recovery_rate}")


def interface_sizes(env: EnvCfg, num_joints: int) -> dict[str, int]:
    """The network sizes an environment and a robot imply (paper: 440, 67, 29, 64).

    The window has `window_frames` (10) frames of `frame_dim` (44 = J + 15) values; s_t is
    `state_dim` (67 = 9 + 2 J); the action one value per joint; the latent size is the
    observation config's (`bwm.observations` derives the per-frame layout from J).
    """
    return {
        "window_dim": env.observations.window_frames * frame_dim(num_joints),
        "state_dim": state_dim(num_joints),
        "action_dim": num_joints,
        "latent_dim": env.observations.latent_dim,
    }


@dataclass(frozen=True, kw_only=True)
class TrainCfg:
    """One training run: the whole configuration, stored in every checkpoint."""

    robot: str = "g1"
    """Registered robot (`bwm.robots.get_robot`)."""
    env: EnvCfg = field(default_factory=EnvCfg)
    """The tracking environment (its `num_threads` is replaced by this run's `num_threads`)."""
    schedule: ScheduleCfg = field(default_factory=ScheduleCfg)
    """The two-phase schedule of 3.5."""
    curriculum: FallenCurriculumCfg = field(default_factory=FallenCurriculumCfg)
    """The fallen-inclination curriculum."""
    policy: Literal["bwm", "mlp"] = "bwm"
    """The Behavior World Model, or the plain MLP tracker baseline."""
    sim: Literal["mujoco", "warp"] = "mujoco"
    """Simulator backend: MuJoCo C on the CPU, or MuJoCo Warp."""
    device: str = "cpu"
    """Torch device of the policy and the environment tensors."""
    num_envs: int = 64
    """Parallel environments per process."""
    corpus: Path | None = None
    """Corpus manifest to train on (default: the training split, seed 0, of the sample corpus:
    never a clip `bwm eval build-splits` holds out)."""
    iterations: int = 100
    """PPO iterations to run (in total, counting those before a resume)."""
    seed: int = 0
    """Seed of the model, the environment and the sampling."""
    out_dir: Path = Path("runs/bwm")
    """Checkpoints and TensorBoard logs go here."""
    resume: Path | None = None
    """Checkpoint to continue exactly where it stopped (bit for bit on the CPU)."""
    init_from: Path | None = None
    """Checkpoint whose weights initialise a new run (fine-tuning); its network settings
    (policy kind, `model`, `mlp_hidden`) replace this config's, as the weights need them."""
    init_action_std: float | None = None
    """With `init_from`: restart the action noise at this std (action units; None keeps the
    checkpoint's). A distilled student's std fits its imitation error, not exploration."""
    critic_warmup_iterations: int = 0
    """First iterations that train only the critic (value loss; actor, world model and
    learning rate untouched), so a distilled or fine-tuned actor's first policy updates follow
    a critic that already values it."""
    save_interval: int = 50
    """Iterations between checkpoints (the last one is always saved)."""
    num_threads: int = 2
    """Torch threads of the update (and simulator threads) on the CPU."""
    rollout_torch_threads: int = 1
    """Torch threads inside the environment's step while collecting (the policy step uses
    num_threads): its tensors are small, and a second torch thread competes with the
    simulator's pool (measured: the environment at 44% of bare stepping with 2, 61% with 1)."""
    progress: bool = True
    """Show a progress bar."""
    ppo: PPOCfg = field(default_factory=PPOCfg)
    """PPO settings."""
    aux: AuxLossCfg = field(default_factory=AuxLossCfg)
    """Eq. (2) weights (BWM only)."""
    model: ModelCfg = field(default_factory=ModelCfg)
    """Network settings (BWM only)."""
    mlp_hidden: tuple[int, ...] = (512, 256, 128)  # BeyondMimic / mjlab tracking
    """Hidden sizes of the MLP baseline's actor."""

    def __post_init__(self) -> None:
        if self.critic_warmup_iterations < 0:
            raise ValueError("critic_warmup_iterations must be >= 0")
        if self.num_envs < 1 or self.iterations < 0 or self.save_interval < 1:
            raise ValueError("num_envs and save_interval must be >= 1, iterations >= 0")
        if self.init_action_std is not None and not (
            math.isfinite(self.init_action_std) and self.init_action_std > 0
        ):
            raise ValueError(f"init_action_std must be > 0, got {self.init_action_std}")
        if self.resume is not None and self.init_from is not None:
            raise ValueError("give either resume or init_from, not both")
        if min(self.num_envs, self.phase_num_envs(2)) < self.ppo.num_minibatches:
            raise ValueError("num_envs must be at least ppo.num_minibatches (split by env)")
        self._check_interfaces()

    def _check_interfaces(self) -> None:
        from bwm.robots import get_robot

        want = interface_sizes(self.env, get_robot(self.robot).num_joints)
        bad = {
            k: (getattr(self.model, k), v) for k, v in want.items() if getattr(self.model, k) != v
        }
        if bad:
            detail = ", ".join(
                f"model.{k} is {m} but the env gives {e}" for k, (m, e) in bad.items()
            )
            raise ValueError(
                f"network and environment disagree: {detail} (robot {self.robot!r}, "
                f"{self.env.observations.window_frames} window frames); set the model sizes "
                "from bwm.train.config.interface_sizes"
            )

    def phase_num_envs(self, phase: int) -> int:
        """Environments per process in schedule phase 1 or 2."""
        return (
            self.schedule.phase2_num_envs if phase == 2 and self.schedule.enabled else self.num_envs
        )

    def phase_env(self, phase: int) -> EnvCfg:
        """The environment of phase 1 (flat, no fallen starts) or 2 (as configured).

        Without a schedule both are the configured env. The simulator's threads are the run's.
        """
        env = dataclasses.replace(self.env, num_threads=self.num_threads)
        if phase == 2 or not self.schedule.enabled:
            return env
        return dataclasses.replace(
            env,
            sampling=dataclasses.replace(env.sampling, terrain_ratio=0.0),
            fallen=dataclasses.replace(env.fallen, fraction=0.0),
        )


R_SAFE_TRAINING = math.inf
"""Training rollouts run the controller with the filter off: the filter is a deployment device
(paper 3.4) and the mixture it would use is still being learned."""


def paper_gpu() -> TrainCfg:
    """The paper's run on one GPU (3.5): MuJoCo Warp, 4096 flat envs, then 512 with terrain."""
    return TrainCfg(
        sim="warp",
        device="cuda",
        num_envs=4096,  # paper 3.5
        iterations=30000,
        save_interval=500,
        schedule=ScheduleCfg(enabled=True),
    )


def cpu_small() -> TrainCfg:
    """A CPU smoke run: MuJoCo C, 64 envs, the small network, a short two-phase schedule."""
    from bwm.model.config import bwm_cpu_small

    return TrainCfg(
        num_envs=64,
        iterations=200,
        model=bwm_cpu_small(),
        schedule=ScheduleCfg(enabled=True, phase2_num_envs=32, switch_iteration=100),
    )


PRESETS = {"default": TrainCfg, "paper-gpu": paper_gpu, "cpu-small": cpu_small}
"""Named run presets (`bwm train --preset NAME`); every field can still be overridden."""
