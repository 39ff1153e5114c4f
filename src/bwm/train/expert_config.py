"""Configuration of the privileged expert's run (`bwm expert`): what, on top of a `TrainCfg`.

The PPO settings are those that kept a distilled MLP student's pose intact in earlier
fine-tuning on this machine (docs/expert.md): a critic warm-up, a small KL-controlled step,
larger batches with few Adam steps, the student's own action std held fixed, and a decaying
behaviour-cloning anchor to the teacher.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from bwm.env.config import EnvCfg, FallenCfg
from bwm.env.expert_env import ExpertEnvCfg
from bwm.train.config import PPOCfg, TrainCfg


@dataclass(frozen=True, kw_only=True)
class AnchorCfg:
    """Behaviour cloning to a teacher beside the PPO loss, with a decaying weight."""

    enabled: bool = True
    """Label every visited state with the teacher and add the anchor to the loss."""
    teacher: str = "holosoma-wbt"
    """Peer policy (`bwm.eval.peers`) whose actions anchor the pose."""
    weight_start: float = 0.1
    """Anchor weight on the first policy update (after the critic warm-up)."""
    weight_end: float = 0.02
    """Weight after `decay_iterations` (linear in between), kept from then on: the path may
    ask for a gait the teacher does not have, the pose should stay the teacher's."""
    decay_iterations: int = 300
    """Policy updates over which the weight falls."""
    cap: float = 20.0
    """Per-sample cap of the squared action error summed over joints (a DAgger MLP student's
    own error is 5-15 after a few hundred iterations): a state the teacher handles badly, or
    one far from anything it saw, pulls no harder than this."""

    def __post_init__(self) -> None:
        if min(self.weight_start, self.weight_end, self.cap) < 0 or self.decay_iterations < 1:
            raise ValueError(f"bad anchor config: {self}")

    def weight(self, policy_updates: int) -> float:
        """The weight after `policy_updates` policy updates (0-based)."""
        if not self.enabled:
            return 0.0
        f = min(max(policy_updates, 0) / self.decay_iterations, 1.0)
        return self.weight_start + f * (self.weight_end - self.weight_start)


@dataclass(frozen=True, kw_only=True)
class PathLimitCfg:
    """Curriculum of the path termination: tighter as the validation path error falls."""

    enabled: bool = True
    """Off: the limit stays at `env.path_limit_m`."""
    trigger_ratio: float = 0.5
    """Tighten when the validation mean path error is below this share of the limit."""
    factor: float = 0.8
    """The limit is multiplied by this when it tightens."""
    min_m: float = 0.3
    """Never tighter than this (a jog's step-to-step sway stays inside it)."""

    def __post_init__(self) -> None:
        if not (0 < self.trigger_ratio <= 1 and 0 < self.factor < 1 and self.min_m > 0):
            raise ValueError(f"bad path-limit curriculum: {self}")


@dataclass(frozen=True, kw_only=True)
class SpeedCurriculumCfg:
    """Curriculum of the reference speed: slow copies first, full speed once they survive."""

    enabled: bool = True
    """Off: every speed copy is sampled from the start."""
    window_iterations: int = 5
    """Training episodes of the last K iterations decide."""
    survival_rate: float = 0.7
    """Raise the ceiling to the next speed when this share of them ended by time-out."""
    min_episodes: int = 32
    """Fewer finished episodes in the window never raise it."""

    def __post_init__(self) -> None:
        if self.window_iterations < 1 or not 0 <= self.survival_rate <= 1 or self.min_episodes < 0:
            raise ValueError(f"bad speed curriculum: {self}")


@dataclass(frozen=True, kw_only=True)
class ValidationCfg:
    """The learning curve's clips: carved out of the training split (`expert_split`)."""

    manifest: Path | None = None
    """Manifest of the validation clips (None: no validation)."""
    interval_iterations: int = 20
    """Iterations between validations (each also writes a checkpoint)."""
    drift_m: float = 0.5  # docs/evaluation.md: the displacement term
    """A clip fails when its horizontal root displacement over `window_s` differs from the
    reference's by more than this, or when it falls (the evaluation's fall terms)."""
    window_s: float = 2.0  # docs/evaluation.md: the displacement term
    """The displacement window."""

    def __post_init__(self) -> None:
        if self.interval_iterations < 1 or self.drift_m <= 0 or self.window_s <= 0:
            raise ValueError(f"bad validation config: {self}")


def expert_train_cfg() -> TrainCfg:
    """The `TrainCfg` of the expert: the MLP on flat ground, small careful PPO steps."""
    return TrainCfg(
        policy="mlp",
        num_envs=128,
        iterations=100000,
        save_interval=1000000,  # checkpoints follow wall time and validations instead
        critic_warmup_iterations=15,
        env=EnvCfg(fallen=FallenCfg(fraction=0.0)),
        ppo=PPOCfg(
            learning_rate=5e-5,
            desired_kl=0.003,
            lr_bounds=(1e-5, 3e-4),
            num_epochs=2,
            num_minibatches=2,
            entropy_coef=0.0,
        ),
        out_dir=Path("runs/expert"),
    )


@dataclass(frozen=True, kw_only=True)
class ExpertCfg:
    """One run of the privileged expert (every field a `bwm expert` flag)."""

    train: TrainCfg = field(default_factory=expert_train_cfg)
    """The PPO run (its policy must be "mlp": the expert is the MLP with privileged inputs)."""
    path: ExpertEnvCfg = field(default_factory=ExpertEnvCfg)
    """The expert's additions to the environment."""
    anchor: AnchorCfg = field(default_factory=AnchorCfg)
    """Behaviour cloning to the teacher."""
    path_limit: PathLimitCfg = field(default_factory=PathLimitCfg)
    """The path termination's curriculum."""
    speed: SpeedCurriculumCfg = field(default_factory=SpeedCurriculumCfg)
    """The reference speed's curriculum."""
    validation: ValidationCfg = field(default_factory=ValidationCfg)
    """The learning curve."""
    student: Path | None = None
    """DAgger-distilled MLP checkpoint the expert starts from (`warm_start`); None: scratch."""
    freeze_log_std: bool = True
    """Hold the action std at the student's (the DAgger fit of its residual error): a std that
    PPO may widen explores by stumbling, which the path termination then punishes."""
    checkpoint_minutes: float = 5.0
    """Wall-clock minutes between checkpoints (atomic; `latest.pt` always the newest)."""

    def __post_init__(self) -> None:
        if self.train.policy != "mlp":
            raise ValueError("the expert is the MLP with privileged inputs: train.policy 'mlp'")
        if self.train.schedule.enabled or self.train.init_from is not None:
            raise ValueError("the expert has no schedule and starts with --student, not init_from")
        if self.checkpoint_minutes <= 0:
            raise ValueError("checkpoint_minutes must be > 0")

    def with_out_dir(self, out: Path) -> ExpertCfg:
        """The same run writing to `out`."""
        return dataclasses.replace(self, train=dataclasses.replace(self.train, out_dir=out))
