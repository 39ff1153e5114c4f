"""Single-step rollout with the KV cache == whole-sequence recompute (building-blocks.md 2.2)."""

import dataclasses
import itertools

import pytest
import torch
from tests.small_model import SMALL

from bwm.model import BehaviorWorldModel, BWMOutput, KVCache, ModelCfg

NUM_ENVS, NUM_FRAMES = 4, 400
SEGMENT_BOUNDS = (0, 37, 120, 121, 250, 283, 400)


def small_model(dtype: torch.dtype) -> BehaviorWorldModel:
    torch.manual_seed(0)
    cfg = dataclasses.replace(
        SMALL, attn_window=ModelCfg().attn_window, encoder_hidden=(16,), decoder_hidden=(16,)
    )
    return BehaviorWorldModel(cfg).to(dtype)


def episode_starts() -> torch.Tensor:
    gen = torch.Generator().manual_seed(1)
    start = torch.rand(NUM_ENVS, NUM_FRAMES, generator=gen) < 0.02
    start[0] = False  # one env never resets: positions run to 399, the ring wraps 12 times
    start[1, [37, 121, 122, 282]] = True  # at, and right after, segment boundaries
    start[2, 0] = True
    return start


def inputs(dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(2)
    s = torch.randn(NUM_ENVS, NUM_FRAMES, 67, generator=gen, dtype=dtype)
    a = torch.randn(NUM_ENVS, NUM_FRAMES, 29, generator=gen, dtype=dtype)
    z = torch.randn(NUM_ENVS, NUM_FRAMES, 64, generator=gen, dtype=dtype)
    return s, a, z, episode_starts()


def roll_out(model, s, a, z, start) -> tuple[BWMOutput, list[KVCache | None]]:
    """Step frame by frame; also return the cache held before each frame."""
    cache, before, outs = None, [], []
    for t in range(s.shape[1]):
        before.append(None if cache is None else cache.clone())
        out, cache = model.step(s[:, t], a[:, t], z[:, t], cache, start[:, t])
        outs.append(out)
    stacked = BWMOutput(*(torch.stack(field, dim=1) for field in zip(*outs, strict=True)))
    return stacked, before


def assert_outputs_close(got: BWMOutput, expected: BWMOutput, tol: float) -> None:
    for name, g, e in zip(BWMOutput._fields, got, expected, strict=True):
        diff = (g - e).abs().max().item()
        assert diff < tol, f"{name}: max abs diff {diff}"


@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-5), (torch.float32, 1e-4)])
def test_step_with_cache_equals_forward_sequence(dtype: torch.dtype, tol: float) -> None:
    model = small_model(dtype)
    s, a, z, start = inputs(dtype)
    with torch.no_grad():
        stepped, before = roll_out(model, s, a, z, start)
        whole = model.forward_sequence(s, a, z, start)
        assert_outputs_close(whole, stepped, tol)
        segments = []
        for t0, t1 in itertools.pairwise(SEGMENT_BOUNDS):
            prefix = before[t0]
            cut = slice(t0, t1)
            segments.append(
                model.forward_sequence(s[:, cut], a[:, cut], z[:, cut], start[:, cut], prefix)
            )
    joined = BWMOutput(*(torch.cat(field, dim=1) for field in zip(*segments, strict=True)))
    assert_outputs_close(joined, stepped, tol)


def test_gradients_reach_the_segment_but_not_the_prefix() -> None:
    model = small_model(torch.float64)
    s, a, z, start = inputs(torch.float64)
    prefix = None
    with torch.no_grad():
        for t in range(40):
            _, prefix = model.step(s[:, t], a[:, t], z[:, t], prefix, start[:, t])
    assert prefix is not None
    prefix.k.requires_grad_()  # even a prefix that asks for gradients gets none
    cut = slice(40, 72)
    out = model.forward_sequence(s[:, cut], a[:, cut], z[:, cut], start[:, cut], prefix)
    weight = model.core.input.weight
    grads = torch.autograd.grad(out.action_mean.sum(), [prefix.k, weight], allow_unused=True)
    assert grads[0] is None
    assert grads[1] is not None and grads[1].abs().sum() > 0


def test_a_clone_is_a_snapshot_that_later_steps_leave_alone() -> None:
    model = small_model(torch.float64)
    s, a, z, _ = inputs(torch.float64)
    with torch.no_grad():
        _, cache = model.step(s[:, 0], a[:, 0], z[:, 0])
        saved = cache.clone()
        kept = saved.clone()
        for t in range(1, 40):  # wraps the ring: every slot is overwritten
            _, cache = model.step(s[:, t], a[:, t], z[:, t], cache)
    for got, expected in zip(saved.to_tuple(), kept.to_tuple(), strict=True):
        assert torch.equal(got, expected)
    assert not torch.equal(cache.k, saved.k)


def test_cache_reset_clears_only_the_masked_envs() -> None:
    model = small_model(torch.float64)
    s, a, z, _ = inputs(torch.float64)
    with torch.no_grad():
        cache = None
        for t in range(5):
            _, cache = model.step(s[:, t], a[:, t], z[:, t], cache)
    mask = torch.tensor([False, True, False, True])
    cleared = cache.reset(mask)
    assert not cleared.valid[mask].any()
    assert torch.equal(cleared.valid[~mask], cache.valid[~mask])
    assert cleared.pos.tolist() == [5, 0, 5, 0]
