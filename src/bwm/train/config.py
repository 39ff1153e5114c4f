"""Training configuration: PPO, the auxiliary losses of Eq. (2), and the run itself."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from bwm.model.config import ModelCfg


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
class TrainCfg:
    """One training run."""

    policy: Literal["bwm", "mlp"] = "bwm"
    """The Behavior World Model, or the plain MLP tracker baseline."""
    sim: Literal["mujoco", "warp"] = "mujoco"
    """Simulator backend: MuJoCo C on the CPU, or MuJoCo Warp."""
    device: str = "cpu"
    """Torch device of the policy and the environment tensors."""
    num_envs: int = 64
    """Parallel environments per process."""
    corpus: Path | None = None
    """Corpus manifest to train on (default: the sample corpus)."""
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
        if self.resume is not None and self.init_from is not None:
            raise ValueError("give either resume or init_from, not both")
        if self.num_envs < self.ppo.num_minibatches:
            raise ValueError("num_envs must be at least ppo.num_minibatches (split by env)")


R_SAFE_TRAINING = math.inf
"""Training rollouts run the controller with the filter off: the filter is a deployment device
(paper 3.4) and the mixture it would use is still being learned."""
