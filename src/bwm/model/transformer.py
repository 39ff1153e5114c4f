"""Causal windowed Transformer with rotary positions, episode masks and a ring-buffer KV cache.

One boolean mask enforces causality, the attention window (a token sees itself and the W - 1
tokens before it) and episode boundaries (paper 3.2). Rotary embeddings (Su et al. 2021) are
applied to queries and keys *before* keys are cached, at the per-env position within the episode,
so the order of slots in the ring buffer does not matter. `forward_sequence` recomputes a segment
attached to a detached cache saved at its start, the sequence-level PPO update of paper 3.5. Its
mask (True = attend): a prefix slot is visible if it was valid at the segment start, lies within
the last W steps of the query and no episode starts in the segment at or before the query; a
segment token j is visible to query i if j <= i, i - j < W and both belong to the same episode.
A query always sees itself, so no row is fully masked. Docs: `docs/architecture.md`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from bwm.model.config import ModelCfg


@dataclass(frozen=True)
class KVCache:
    """Per-layer ring buffers of the last W rotated keys and values of every env.

    The step that writes token t uses slot t % W. A step *consumes* its cache: it writes the new
    keys and values into `k` and `v` in place (a copy per step would cost more than the step at
    thousands of envs) and returns the cache to use next. To keep the state at some step, e.g. as
    the prefix of a rollout segment, take `.clone()`; an exported graph does the same.
    """

    k: Tensor
    """Rotated keys, shape (B, L, W, H, Dh)."""
    v: Tensor
    """Values, shape (B, L, W, H, Dh)."""
    valid: Tensor
    """Slots holding a token of the env's current episode, bool (B, W); shared by all layers."""
    pos: Tensor
    """Rotary position of the env's next token (0 at an episode start), int64 (B,)."""
    t: Tensor
    """Tokens written since the cache was created; the next one goes to slot t % W. int64 (B,)."""

    @classmethod
    def empty(
        cls,
        batch_size: int,
        cfg: ModelCfg,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> KVCache:
        """A cache with no valid slot, for `batch_size` envs."""
        shape = (batch_size, cfg.num_layers, cfg.attn_window, cfg.num_heads, cfg.head_dim)
        zeros = torch.zeros(batch_size, dtype=torch.long, device=device)
        return cls(
            k=torch.zeros(shape, device=device, dtype=dtype),
            v=torch.zeros(shape, device=device, dtype=dtype),
            valid=torch.zeros(batch_size, cfg.attn_window, dtype=torch.bool, device=device),
            pos=zeros,
            t=zeros.clone(),
        )

    @property
    def batch_size(self) -> int:
        """Number of envs B."""
        return self.k.shape[0]

    @property
    def window(self) -> int:
        """Ring size W."""
        return self.k.shape[2]

    def reset(self, mask: Tensor) -> KVCache:
        """Forget the history of the envs in `mask`, bool (B,): their next token starts an episode.

        Old keys stay in memory but are never attended to again.
        """
        return KVCache(
            k=self.k,
            v=self.v,
            valid=self.valid & ~mask[:, None],
            pos=torch.where(mask, torch.zeros_like(self.pos), self.pos),
            t=self.t,
        )

    def detach(self) -> KVCache:
        """The same tensors, cut from the autograd graph (no copy)."""
        return KVCache(**{f.name: getattr(self, f.name).detach() for f in fields(self)})

    def clone(self) -> KVCache:
        """A copy that shares no storage with this cache."""
        return KVCache(**{f.name: getattr(self, f.name).clone() for f in fields(self)})

    def select(self, index: Tensor | slice) -> KVCache:
        """The caches of a subset of envs (e.g. a minibatch), indexed along B."""
        return KVCache(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def to_tuple(self) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """(k, v, valid, pos, t), the explicit tensors an exported graph passes around."""
        return self.k, self.v, self.valid, self.pos, self.t

    def nbytes(self) -> int:
        """Memory held by the cache in bytes."""
        return sum(t.numel() * t.element_size() for t in self.to_tuple())


def rope_angles(pos: Tensor, head_dim: int, base: float) -> tuple[Tensor, Tensor]:
    """Cosines and sines of the rotary angles at integer positions.

    Args:
        pos: Positions, int64, any shape P.
        head_dim: Channels per head Dh (even).
        base: Frequency base.

    Returns:
        (cos, sin), each float64 of shape P + (Dh // 2,).
    """
    # float64: episodes at 50 Hz reach positions of 1e5 and more, where float32 angles would
    # carry errors of 1e-2 rad; the cost is a few hundred numbers per step.
    exponent = torch.arange(0, head_dim, 2, dtype=torch.float64, device=pos.device) / head_dim
    angles = pos.to(torch.float64)[..., None] * base**-exponent
    return angles.cos(), angles.sin()


def apply_rope(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate channel pairs (i, i + Dh/2) of every head by the angles of its position.

    Args:
        x: Queries or keys, shape (..., H, Dh).
        cos: Shape (..., Dh // 2), same dtype as x, broadcast over heads.
        sin: Like cos.

    Returns:
        The rotated tensor, shape (..., H, Dh).
    """
    x1, x2 = x.chunk(2, dim=-1)
    c, s = cos[..., None, :], sin[..., None, :]
    return torch.cat((x1 * c - x2 * s, x1 * s + x2 * c), dim=-1)


def sequence_positions(episode_start: Tensor, pos0: Tensor) -> Tensor:
    """Rotary position of every token of a segment.

    Args:
        episode_start: True where a token begins an episode, bool (B, T).
        pos0: Position of the segment's first token if it continues an episode, int64 (B,).

    Returns:
        Positions, int64 (B, T): steps since the last episode start, or pos0 + index before one.
    """
    idx = torch.arange(episode_start.shape[1], device=episode_start.device)
    # The latest start at or before each token, as a (T, T) masked max rather than a cummax:
    # ONNX has no cummax, and T is a segment (tens to a few hundred tokens).
    earlier = (idx[None, :] <= idx[:, None]) & episode_start[:, None, :]
    last_start = torch.where(earlier, idx, -1).amax(dim=-1)
    return torch.where(last_start >= 0, idx - last_start, pos0[:, None] + idx)


def segment_mask(episode_start: Tensor, window: int) -> Tensor:
    """Which segment tokens each segment token attends to (True = attend).

    Args:
        episode_start: True where a token begins an episode, bool (B, T).
        window: Attention window W; a token sees itself and the W - 1 tokens before it.

    Returns:
        Bool (B, T, T) indexed [b, query i, key j]: j <= i, i - j < W, same episode.
    """
    idx = torch.arange(episode_start.shape[1], device=episode_start.device)
    lag = idx[:, None] - idx[None, :]
    episode = episode_start.long().cumsum(dim=1)
    same_episode = episode[:, :, None] == episode[:, None, :]
    return (lag >= 0) & (lag < window) & same_episode


def prefix_mask(episode_start: Tensor, prefix: KVCache, window: int) -> Tensor:
    """Which slots of a cache saved before the segment each segment token attends to.

    Slot j of a cache that has seen t tokens holds the token written (t - 1 - j) mod W + 1 steps
    before the segment's first token, so query i is that plus i steps after it.

    Args:
        episode_start: True where a token begins an episode, bool (B, T).
        prefix: The cache saved just before the segment's first token.
        window: Attention window W (the cache's ring size).

    Returns:
        Bool (B, T, W): the slot is valid, within the window, and no episode started since.
    """
    ring = prefix.window
    i = torch.arange(episode_start.shape[1], device=episode_start.device)
    j = torch.arange(ring, device=episode_start.device)
    age = i[None, :, None] + 1 + torch.remainder(prefix.t[:, None, None] - 1 - j, ring)
    same_episode = episode_start.long().cumsum(dim=1) == 0
    return prefix.valid[:, None, :] & (age < window) & same_episode[:, :, None]


def _write_slot(
    keys: Tensor, values: Tensor, envs: Tensor, slot: Tensor, k: Tensor, v: Tensor
) -> tuple[Tensor, Tensor]:
    """Put one token's k, v (B, 1, H, Dh) into ring slot `slot` (B,) of keys, values (B, W, H, Dh).

    Eagerly the ring is written in place. An exported graph cannot mutate its inputs, and the
    scatter ONNX gets for the indexed write costs 3.2 ms per step in ONNX Runtime (most of its
    step), so there the slot is selected into a new ring instead (the same values).
    """
    if torch.compiler.is_exporting():
        at = (torch.arange(keys.shape[1], device=slot.device) == slot[:, None])[..., None, None]
        return torch.where(at, k, keys), torch.where(at, v, values)
    keys[envs, slot] = k[:, 0]
    values[envs, slot] = v[:, 0]
    return keys, values


def attend_one_query(q: Tensor, k: Tensor, v: Tensor, valid: Tensor) -> Tensor:
    """Softmax attention of one query per env over a ring of keys; SDPA's values.

    Written out because for one query SDPA's CPU kernel (built for query blocks) is slower with
    two threads than with one: at 64 envs these two reductions take 0.2 ms a layer, SDPA 0.37.

    Args:
        q: Queries, (B, 1, H, Dh).
        k: Keys, (B, W, H, Dh).
        v: Values, (B, W, H, Dh).
        valid: Bool (B, W), True = attend; each row must allow at least one key.

    Returns:
        Attention output, (B, 1, H, Dh).
    """
    scores = (k * q).sum(-1) * q.shape[-1] ** -0.5
    weights = scores.masked_fill(~valid[..., None], float("-inf")).softmax(dim=1)
    return (weights[..., None] * v).sum(dim=1, keepdim=True)


class Block(nn.Module):
    """One pre-norm Transformer layer: x + Attn(LN(x)), then x + FFN(LN(x))."""

    def __init__(self, cfg: ModelCfg) -> None:
        super().__init__()
        self.num_heads, self.head_dim = cfg.num_heads, cfg.head_dim
        self.norm1 = nn.LayerNorm(cfg.d_model)
        self.qkv = nn.Linear(cfg.d_model, 3 * cfg.d_model)
        self.proj = nn.Linear(cfg.d_model, cfg.d_model)
        self.norm2 = nn.LayerNorm(cfg.d_model)
        self.ffn = nn.Sequential(
            nn.Linear(cfg.d_model, cfg.ffn_dim), nn.GELU(), nn.Linear(cfg.ffn_dim, cfg.d_model)
        )

    def qkv_rotated(self, x: Tensor, cos: Tensor, sin: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Queries and keys rotated to their positions, and values, each (B, T, H, Dh)."""
        b, t, _ = x.shape
        qkv = self.qkv(self.norm1(x)).view(b, t, 3, self.num_heads, self.head_dim)
        # Queries and keys rotate together: half the small ops of the single-token step.
        q, k = apply_rope(qkv[:, :, :2], cos[:, :, None], sin[:, :, None]).unbind(2)
        return q, k, qkv[:, :, 2]

    def attend(self, x: Tensor, q: Tensor, k: Tensor, v: Tensor, mask: Tensor) -> Tensor:
        """Finish the layer: masked attention of q (B, T, H, Dh) over k, v (B, S, H, Dh).

        The mask is bool (B, 1, T, S), True = attend; every row must allow at least one key.
        """
        a = F.scaled_dot_product_attention(
            q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2), attn_mask=mask
        )
        return self.finish(x, a.transpose(1, 2))

    def finish(self, x: Tensor, a: Tensor) -> Tensor:
        """The rest of the layer after attention output `a` (B, T, H, Dh): projection and FFN."""
        x = x + self.proj(a.reshape(x.shape))
        return x + self.ffn(self.norm2(x))


class CausalTransformer(nn.Module):
    """e_t (input_dim) -> Linear -> pre-norm layers -> LayerNorm -> hidden state (d_model)."""

    def __init__(self, cfg: ModelCfg) -> None:
        super().__init__()
        self.cfg = cfg
        self.input = nn.Linear(cfg.input_dim, cfg.d_model)
        blocks = [Block(cfg) for _ in range(cfg.num_layers)]
        self.blocks = nn.ModuleList(blocks)
        self._block_list = blocks  # the same modules, typed for the loops below
        self.norm = nn.LayerNorm(cfg.d_model)

    def _angles(self, pos: Tensor, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
        cos, sin = rope_angles(pos, self.cfg.head_dim, self.cfg.rope_base)
        return cos.to(dtype), sin.to(dtype)

    def step(self, e: Tensor, cache: KVCache) -> tuple[Tensor, KVCache]:
        """Advance every env by one token (for rollouts under no_grad).

        Args:
            e: Per-frame inputs, shape (B, input_dim).
            cache: State after the previous token (apply `KVCache.reset` first where needed).
                Consumed: its key and value buffers are updated in place.

        Returns:
            (hidden, cache): final hidden states (B, d_model) and the cache including this token.
        """
        x = self.input(e)[:, None]
        envs = torch.arange(e.shape[0], device=e.device)
        slot = cache.t % cache.window
        # The slot written now held the token W steps back, so the ring is exactly the window.
        valid = cache.valid | (torch.arange(cache.window, device=e.device) == slot[:, None])
        cos, sin = self._angles(cache.pos[:, None], x.dtype)
        rings = []
        for layer, block in enumerate(self._block_list):
            q, k, v = block.qkv_rotated(x, cos, sin)
            keys, values = _write_slot(cache.k[:, layer], cache.v[:, layer], envs, slot, k, v)
            rings.append((keys, values))
            x = block.finish(x, attend_one_query(q, keys, values, valid))
        k_all, v_all = cache.k, cache.v  # written in place
        if torch.compiler.is_exporting():
            k_all, v_all = (torch.stack(r, dim=1) for r in zip(*rings, strict=True))
        new = KVCache(k=k_all, v=v_all, valid=valid, pos=cache.pos + 1, t=cache.t + 1)
        return self.norm(x[:, 0]), new

    def forward_sequence(
        self, e: Tensor, episode_start: Tensor, prefix: KVCache | None = None
    ) -> Tensor:
        """Run a whole segment at once, optionally continuing from a saved cache.

        Args:
            e: Per-frame inputs, shape (B, T, input_dim).
            episode_start: True where a token begins an episode, bool (B, T). Without a prefix
                the first token starts one whatever its flag says.
            prefix: Cache saved just before the segment's first token, or None. It is detached:
                gradients reach only the segment's own tokens.

        Returns:
            Final hidden states, shape (B, T, d_model).
        """
        x = self.input(e)
        mask = segment_mask(episode_start, self.cfg.attn_window)
        pos0 = torch.zeros(e.shape[0], dtype=torch.long, device=e.device)
        if prefix is not None:
            prefix = prefix.detach()
            pos0 = prefix.pos
            mask = torch.cat((prefix_mask(episode_start, prefix, self.cfg.attn_window), mask), -1)
        cos, sin = self._angles(sequence_positions(episode_start, pos0), x.dtype)
        for layer, block in enumerate(self._block_list):
            q, k, v = block.qkv_rotated(x, cos, sin)
            if prefix is not None:
                k = torch.cat((prefix.k[:, layer], k), dim=1)
                v = torch.cat((prefix.v[:, layer], v), dim=1)
            x = block.attend(x, q, k, v, mask[:, None])
        return self.norm(x)
