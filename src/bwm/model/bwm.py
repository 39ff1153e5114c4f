"""The Behavior World Model: encoder E, causal Transformer and heads (paper 3.2, Figure 2b)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from bwm.model.config import ModelCfg
from bwm.model.encoder import ReferenceEncoder
from bwm.model.heads import BWMOutput, Heads
from bwm.model.normalizer import RunningNormalizer
from bwm.model.transformer import CausalTransformer, KVCache


def store_weights_input_major_(module: nn.Module) -> nn.Module:
    """Hold every Linear weight (out, in) as the transpose of a contiguous (in, out) array.

    Same values, shapes and state_dict. A one-row input, the deployed single-robot step, then
    runs as x @ W_t with W_t contiguous, which MKL's GEMV reads about 3x faster than the
    default layout (measured here: 1 MB of weights, one thread, 40 vs 64-130 us); batched
    GEMMs are unaffected.
    """
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            layer.weight = nn.Parameter(layer.weight.detach().t().contiguous().t())
    return module


class BehaviorWorldModel(nn.Module):
    """Acts and predicts: (s_t, a_{t-1}, z_t) -> (a_t, s_hat_{t+1}, G_t).

    `step` is the single-token path used by rollouts, evaluation and deployment; `forward_sequence`
    recomputes a whole segment (the PPO update). Both give the same outputs for the same tokens.
    """

    def __init__(self, cfg: ModelCfg | None = None) -> None:
        """Build the network from `cfg` (the paper's configuration when None)."""
        super().__init__()
        self.cfg = cfg if cfg is not None else ModelCfg()
        self.encoder = ReferenceEncoder(self.cfg)
        # Joint velocities reach 20 rad/s beside unit-scale angles: s_t enters normalized.
        self.state_normalizer = RunningNormalizer(self.cfg.state_dim)
        self.core = CausalTransformer(self.cfg)
        self.heads = Heads(self.cfg)
        store_weights_input_major_(self)

    def encode(self, window: Tensor) -> Tensor:
        """Latent command z_raw = E(c_t): (..., window_dim) -> (..., latent_dim)."""
        return self.encoder(window)

    def empty_cache(self, batch_size: int) -> KVCache:
        """A fresh cache for `batch_size` envs on the model's device and dtype."""
        p = self.heads.action_log_std
        return KVCache.empty(batch_size, self.cfg, device=p.device, dtype=p.dtype)

    def step(
        self,
        s: Tensor,
        a_prev: Tensor,
        z: Tensor,
        cache: KVCache | None = None,
        reset: Tensor | None = None,
    ) -> tuple[BWMOutput, KVCache]:
        """One control step for a batch of envs.

        Args:
            s: Proprioception s_t, (B, state_dim).
            a_prev: Previous action a_{t-1}, (B, action_dim).
            z: Latent command (filtered at deployment), (B, latent_dim).
            cache: The cache returned by the previous step, or None to start fresh. Consumed:
                its buffers are updated in place (`.clone()` it first to keep a prefix).
            reset: Bool (B,): this env's token starts a new episode; None for no reset.

        Returns:
            (out, cache): outputs with leading shape (B,), and the cache including this token.
        """
        if cache is None:
            cache = self.empty_cache(s.shape[0])
        if reset is not None:
            cache = cache.reset(reset)
        e = torch.cat((self.state_normalizer(s), a_prev, z), dim=-1)
        h, cache = self.core.step(e, cache)
        return self.heads(h), cache

    def forward_sequence(
        self,
        s: Tensor,
        a_prev: Tensor,
        z: Tensor,
        episode_start: Tensor,
        prefix: KVCache | None = None,
    ) -> BWMOutput:
        """All T tokens of a segment at once, optionally attached to a detached prefix.

        Args:
            s: Proprioception, (B, T, state_dim).
            a_prev: Previous actions, (B, T, action_dim).
            z: Latent commands, (B, T, latent_dim).
            episode_start: Bool (B, T): the token starts an episode (the `reset` passed to `step`).
            prefix: A clone of the cache taken before the segment's first token, or None.

        Returns:
            Outputs with leading shape (B, T).
        """
        e = torch.cat((self.state_normalizer(s), a_prev, z), dim=-1)
        return self.heads(self.core.forward_sequence(e, episode_start, prefix))

    def forward(
        self,
        s: Tensor,
        a_prev: Tensor,
        z: Tensor,
        episode_start: Tensor,
        prefix: KVCache | None = None,
    ) -> BWMOutput:
        """Alias of `forward_sequence`."""
        return self.forward_sequence(s, a_prev, z, episode_start, prefix)
