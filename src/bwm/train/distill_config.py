"""Configuration of `bwm distill` (DAgger from released trackers) and its two schedules."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from bwm.model.config import MODEL_PRESETS, ModelCfg
from bwm.train.config import AuxLossCfg, PPOCfg, TrainCfg


@dataclass(frozen=True, kw_only=True)
class DistillCfg:
    """One distillation run: a student imitating teachers on the states it visits itself."""

    teachers: tuple[str, ...] = ("holosoma-wbt",)
    """Teacher policies by peer name (`bwm.eval.peers`); per clip the one with the higher
    tracking reward labels the student's states (a small expert library)."""
    policy: Literal["bwm", "mlp"] = "bwm"
    """The student: the Behavior World Model, or the MLP baseline (for ablations)."""
    model_preset: Literal["paper", "cpu-small"] = "paper"
    """Network of the BWM student (`bwm.model.config.MODEL_PRESETS`)."""
    model: ModelCfg | None = None
    """Explicit network settings; None: those of `model_preset`."""
    mlp_hidden: tuple[int, ...] = (512, 256, 128)  # BeyondMimic / mjlab tracking
    """Hidden sizes of the MLP student's actor."""
    aux: AuxLossCfg = field(default_factory=AuxLossCfg)
    """Eq. (2) world-model weights (paper values), added to the imitation loss."""
    world_model_losses: bool = True
    """Train the Eq. (2) terms; False zeroes every weight of `aux` (ablation)."""
    sim: Literal["mujoco", "warp"] = "mujoco"
    """Simulator backend."""
    device: str = "cpu"
    """Torch device of the student and the environment tensors."""
    num_envs: int = 64
    """Parallel environments (the student and the teachers act for all of them at once)."""
    corpus: Path | None = None
    """Corpus manifest to distil on (default: the training split, seed 0, of the sample corpus:
    never a clip `bwm eval build-splits` holds out)."""
    iterations: int = 200
    """DAgger iterations (in total, counting those before a resume)."""
    steps_per_env: int = 24
    """Rollout segment length T per environment and iteration."""
    num_epochs: int = 2
    """Passes of the update over each segment."""
    num_minibatches: int = 4
    """Minibatches per epoch, split by environment, each holding whole segments."""
    learning_rate: float = 5e-4
    """Adam learning rate at the first iteration."""
    final_learning_rate: float = 5e-5
    """Learning rate at the last iteration (cosine decay in between)."""
    max_grad_norm: float = 1.0  # rsl_rl default
    """Gradient clipping norm."""
    beta_start: float = 1.0  # Ross et al. 2011: the first iteration follows the teacher
    """Probability that the teacher's action is executed at iteration 0."""
    beta_decay: float = 0.97
    """beta_i = max(beta_min, beta_start * beta_decay**i)."""
    beta_min: float = 0.0
    """Floor of the teacher's share of executed actions."""
    filter_r_safe: float = math.inf
    """R_safe of the OOD filter (paper 3.4) the BWM student acts through while it learns: inf
    trains the unfiltered network; a finite radius (the deployed 3.0) trains the controller as
    it is deployed, the action head fed the retracted commands it will see (a deviation: the
    paper trains unfiltered and filters only at deployment)."""
    fit_log_std: bool = True
    """Fit the action log-std by the Gaussian likelihood of the teacher's action (mean
    detached), so PPO fine-tuning starts from the student's residual error."""
    score_s: float = 10.0
    """Seconds of each clip every teacher plays to decide which one labels it (one teacher:
    no scoring)."""
    seed: int = 0
    """Seed of the student, the environment, the mixing and the sampling."""
    out_dir: Path = Path("runs/distill")
    """Checkpoints and TensorBoard logs go here."""
    resume: Path | None = None
    """Checkpoint of a distillation run to continue."""
    init_from: Path | None = None
    """Checkpoint whose student weights start a new run."""
    save_interval: int = 25
    """Iterations between checkpoints (the last one is always saved)."""
    num_threads: int = 2
    """Torch threads of the student (and simulator threads) on the CPU."""
    rollout_torch_threads: int = 1
    """Torch threads inside the environment's step while collecting."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        if not self.teachers:
            raise ValueError("give at least one teacher")
        if not 0.0 <= self.beta_min <= 1.0 or not 0.0 <= self.beta_start <= 1.0:
            raise ValueError("beta_start and beta_min must be in [0, 1]")
        if not 0.0 < self.beta_decay <= 1.0:
            raise ValueError("beta_decay must be in (0, 1]")
        if self.learning_rate <= 0 or self.final_learning_rate <= 0:
            raise ValueError("learning rates must be positive")
        if self.score_s <= 0:
            raise ValueError("score_s must be positive")
        if math.isnan(self.filter_r_safe) or self.filter_r_safe < 0:
            raise ValueError(f"filter_r_safe must be >= 0 or inf, got {self.filter_r_safe}")
        if self.policy == "mlp" and math.isfinite(self.filter_r_safe):
            raise ValueError("the MLP student has no world model to filter with: filter_r_safe inf")
        if self.resume is not None and self.init_from is not None:
            raise ValueError("give either resume or init_from, not both")

    @property
    def network(self) -> ModelCfg:
        """The student's network settings."""
        return self.model if self.model is not None else MODEL_PRESETS[self.model_preset]()

    @property
    def aux_weights(self) -> AuxLossCfg:
        """Eq. (2) weights in effect (all zero when the world-model terms are off)."""
        if self.world_model_losses:
            return self.aux
        return AuxLossCfg(recon=0.0, cycle=0.0, next_state=0.0, gmm_nll=0.0)

    def train_cfg(self) -> TrainCfg:
        """The `TrainCfg` a checkpoint carries, so every loader builds the student from it."""
        return TrainCfg(
            policy=self.policy,
            sim=self.sim,
            device=self.device,
            num_envs=self.num_envs,
            corpus=self.corpus,
            iterations=self.iterations,
            seed=self.seed,
            out_dir=self.out_dir,
            save_interval=self.save_interval,
            num_threads=self.num_threads,
            rollout_torch_threads=self.rollout_torch_threads,
            progress=self.progress,
            ppo=PPOCfg(
                num_steps_per_env=self.steps_per_env,
                num_epochs=self.num_epochs,
                num_minibatches=self.num_minibatches,
                learning_rate=self.learning_rate,
                desired_kl=None,
                max_grad_norm=self.max_grad_norm,
            ),
            aux=self.aux_weights,
            model=self.network,
            mlp_hidden=self.mlp_hidden,
        )


def beta_at(cfg: DistillCfg, iteration: int) -> float:
    """The teacher's share of executed actions at `iteration` (Ross et al.'s beta_i = p^i)."""
    return max(cfg.beta_min, cfg.beta_start * cfg.beta_decay**iteration)


def learning_rate_at(cfg: DistillCfg, iteration: int) -> float:
    """Cosine decay from `learning_rate` at 0 to `final_learning_rate` at the last iteration."""
    last = max(cfg.iterations - 1, 1)
    w = 0.5 * (1.0 + math.cos(math.pi * min(iteration, last) / last))
    return cfg.final_learning_rate + (cfg.learning_rate - cfg.final_learning_rate) * w
