"""Configuration of the Behavior World Model network (paper 3.2, Eq. 1)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class ModelCfg:
    """Sizes of the encoder, the causal Transformer, the heads and the critic."""

    window_dim: int = 440  # paper 3.2
    """Size of the reference window c_t: 10 future frames of 44 numbers."""
    state_dim: int = 67  # paper 3.1
    """Size of the proprioceptive observation s_t."""
    action_dim: int = 29  # paper 3.1
    """Number of PD joint targets a_t (the G1's actuated joints)."""
    latent_dim: int = 64  # paper 3.2
    """Size of the latent behaviour command z_t."""
    num_tokens: int = 2  # paper 3.2
    """The latent is read as this many equal tokens; FSQ is per scalar, so this is only a view."""
    fsq_levels: int = 32  # paper 3.2
    """Quantization levels per latent dimension in the training-only FSQ branch."""
    encoder_hidden: tuple[int, ...] = (512, 256)
    """Hidden widths of the reference encoder E (440 -> 64).

    Not given by the paper. Widths bracket the 440-d input so the MLP is not a bottleneck before
    the 64-d latent, while keeping E at about a tenth of a deployed step's compute.
    """
    decoder_hidden: tuple[int, ...] = (256, 512)
    """Hidden widths of the "small kinematic MLP" decoder (64 -> 440); E mirrored."""
    d_model: int = 256  # paper 3.2
    """Width of the Transformer; e_t (160) is projected to it."""
    num_layers: int = 6  # paper 3.2
    """Number of pre-norm Transformer layers."""
    num_heads: int = 4  # paper 3.2
    """Attention heads per layer."""
    attn_window: int = 32  # paper 3.2
    """Frames a token attends to, itself included (it sees the 31 before it)."""
    ffn_dim: int = 1024
    """Hidden width of each feed-forward block; not given by the paper, the usual 4 x d_model."""
    rope_base: float = 10000.0
    """Base of the rotary frequencies (Su et al. 2021); not given by the paper."""
    num_mixtures: int = 4  # paper 3.2
    """Components K of the diagonal Gaussian mixture over the next latent."""
    init_action_log_std: float = 0.0
    """Initial value of the learned state-independent action log-std (std 1, rsl_rl's default)."""
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    """Hidden widths of the critic MLP over the privileged observation; not given by the paper."""

    def __post_init__(self) -> None:
        for name in _POSITIVE_FIELDS:
            if getattr(self, name) < 1:
                raise ValueError(f"ModelCfg.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("encoder_hidden", "decoder_hidden", "critic_hidden"):
            if any(width < 1 for width in getattr(self, name)):
                raise ValueError(f"ModelCfg.{name} widths must be >= 1, got {getattr(self, name)}")
        if self.latent_dim % self.num_tokens:
            raise ValueError(
                f"latent_dim {self.latent_dim} must split into num_tokens {self.num_tokens} "
                "equal tokens"
            )
        if self.fsq_levels < 2:
            raise ValueError(f"fsq_levels must be >= 2, got {self.fsq_levels}")
        if self.d_model % self.num_heads or (self.d_model // self.num_heads) % 2:
            raise ValueError(
                f"d_model {self.d_model} must split into num_heads {self.num_heads} heads of "
                "even size (rotary embeddings rotate pairs of channels)"
            )
        if not (self.rope_base > 1.0 and math.isfinite(self.rope_base)):
            raise ValueError(f"rope_base must be a finite number > 1, got {self.rope_base}")
        if not math.isfinite(self.init_action_log_std):
            raise ValueError(f"init_action_log_std must be finite, got {self.init_action_log_std}")

    @property
    def input_dim(self) -> int:
        """Size of the per-frame input e_t = [s_t, a_{t-1}, z_t] (160 in the paper)."""
        return self.state_dim + self.action_dim + self.latent_dim

    @property
    def head_dim(self) -> int:
        """Channels per attention head."""
        return self.d_model // self.num_heads

    @property
    def gmm_dim(self) -> int:
        """Outputs of the mixture head: K logits, K means and K log-sigmas (516 in the paper)."""
        return self.num_mixtures * (1 + 2 * self.latent_dim)

    @property
    def receptive_field(self) -> int:
        """Frames that can influence one output: num_layers * (window - 1) + 1 (187)."""
        return self.num_layers * (self.attn_window - 1) + 1


_POSITIVE_FIELDS = (
    "window_dim",
    "state_dim",
    "action_dim",
    "latent_dim",
    "num_tokens",
    "d_model",
    "num_layers",
    "num_heads",
    "attn_window",
    "ffn_dim",
    "num_mixtures",
)


def bwm_paper() -> ModelCfg:
    """The configuration of the paper (GigaBrain-WBC-0.5, 3.2). Returns a fresh object."""
    return ModelCfg()


def bwm_cpu_small() -> ModelCfg:
    """A narrower, shallower network with the paper's interfaces, for CPU smoke runs.

    Same inputs, latent, mixture, window and heads; 3 layers of width 128 instead of 6 of 256
    (about an eighth of the update's FLOPs), so a CPU learning check fits in minutes.
    """
    return ModelCfg(
        d_model=128,
        num_layers=3,
        ffn_dim=512,
        encoder_hidden=(256, 128),
        decoder_hidden=(128, 256),
        critic_hidden=(256, 128),
    )


MODEL_PRESETS = {"paper": bwm_paper, "cpu-small": bwm_cpu_small}
"""Named network presets (`bwm train --model-preset`)."""
