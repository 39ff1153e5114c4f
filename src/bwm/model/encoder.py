"""Reference encoder E and its training-only FSQ branch (paper 3.2, Figure 2a).

E maps the (noised, masked) reference window c_t to the continuous latent z_raw that the policy
consumes. During training a finite scalar quantizer and a small decoder reconstruct the *clean,
unmasked* window from the quantized latent, and the reconstruction is re-encoded and aligned with
the original continuous latent: L_recon and L_cycle of Eq. (2). The policy never sees the
quantized latent; quantization only regularizes the shape of the latent space.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from bwm.model.config import ModelCfg
from bwm.model.fsq import fsq
from bwm.model.normalizer import RunningNormalizer


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    """A plain MLP: Linear + SiLU per hidden width, then a linear output layer.

    Args:
        in_dim: Input features.
        hidden: Hidden widths, possibly empty.
        out_dim: Output features.

    Returns:
        The module; it maps (..., in_dim) to (..., out_dim).
    """
    layers: list[nn.Module] = []
    width = in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.SiLU()]
        width = h
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


class ReferenceEncoder(nn.Module):
    """E (440 -> 64) with the FSQ + decoder branch used only by the auxiliary losses."""

    def __init__(self, cfg: ModelCfg) -> None:
        super().__init__()
        self.fsq_levels = cfg.fsq_levels
        self.normalizer = RunningNormalizer(cfg.window_dim)
        self.encoder = mlp(cfg.window_dim, cfg.encoder_hidden, cfg.latent_dim)
        self.decoder = mlp(cfg.latent_dim, cfg.decoder_hidden, cfg.window_dim)

    def forward(self, window: Tensor) -> Tensor:
        """Encode reference windows.

        Args:
            window: c_t, shape (..., window_dim).

        Returns:
            z_raw, the continuous latent command, shape (..., latent_dim).
        """
        return self.encoder(self.normalizer(window))

    def reconstruct(self, z_raw: Tensor) -> Tensor:
        """Decode the FSQ-quantized latent back to a reference window (training only).

        Args:
            z_raw: Continuous latent, shape (..., latent_dim).

        Returns:
            Reconstructed clean window, shape (..., window_dim).
        """
        return self.decoder(fsq(z_raw, self.fsq_levels))


def reference_losses_per_sample(
    encoder: ReferenceEncoder, z_raw: Tensor, window_clean: Tensor
) -> tuple[Tensor, Tensor]:
    """L_recon and L_cycle of Eq. (2) for every sample.

    Args:
        encoder: The reference encoder whose branch is trained.
        z_raw: E(noised, masked c_t), as fed to the policy, shape (..., latent_dim).
        window_clean: The clean, unmasked window c_t, shape (..., window_dim).

    Returns:
        (recon, cycle): mean squared errors over the window and over the latent, shape (...,).
    """
    recon = encoder.reconstruct(z_raw)
    l_recon = (recon - window_clean).square().mean(dim=-1)
    # The target side (the original continuous latent) is detached. The cycle term weighs 100x the
    # reconstruction in Eq. (2); left attached it would also pull the policy's latent toward
    # whatever the decoder currently produces, and shrinking both together is a cheap way to
    # lower it. Detached, it shapes the decoder and E's response to reconstructions, while z_raw
    # itself is moved only by PPO and by the reconstruction through the quantizer.
    l_cycle = (encoder(recon) - z_raw.detach()).square().mean(dim=-1)
    return l_recon, l_cycle


def masked_mean(x: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean of x over the entries where mask is True (all entries when mask is None).

    Args:
        x: Values, any shape.
        mask: Bool or 0/1 weights broadcastable to x, or None.

    Returns:
        A scalar; 0 when the mask selects nothing (no NaN).
    """
    if mask is None:
        return x.mean()
    weight = mask.to(x.dtype).expand_as(x)
    return (x * weight).sum() / weight.sum().clamp_min(1.0)


def reference_losses(
    encoder: ReferenceEncoder,
    z_raw: Tensor,
    window_clean: Tensor,
    mask: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """L_recon and L_cycle of Eq. (2), averaged over the valid samples.

    Args:
        encoder: The reference encoder whose branch is trained.
        z_raw: E(noised, masked c_t), shape (..., latent_dim).
        window_clean: The clean, unmasked window, shape (..., window_dim).
        mask: Which samples count, bool of shape (...,), or None for all.

    Returns:
        (L_recon, L_cycle), two scalars.
    """
    l_recon, l_cycle = reference_losses_per_sample(encoder, z_raw, window_clean)
    return masked_mean(l_recon, mask), masked_mean(l_cycle, mask)


__all__ = [
    "ReferenceEncoder",
    "masked_mean",
    "mlp",
    "reference_losses",
    "reference_losses_per_sample",
]
