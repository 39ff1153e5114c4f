"""Running normalization: merged moments equal those of the concatenated samples."""

from __future__ import annotations

import numpy as np
import torch
from tests.small_model import SMALL

from bwm.model import BehaviorWorldModel
from bwm.model.normalizer import RunningNormalizer


def test_starts_as_identity():
    x = torch.randn(5, 3)
    norm = RunningNormalizer(3, eps=0.0)
    torch.testing.assert_close(norm(x), x)


def test_updates_merge_to_the_statistics_of_all_samples():
    gen = torch.Generator().manual_seed(0)
    batches = [torch.randn(n, 4, generator=gen) * 5 + 3 for n in (7, 1, 30)]
    norm = RunningNormalizer(4)
    for b in batches:
        norm.update(b)
    every = torch.cat(batches).double().numpy()
    np.testing.assert_allclose(norm.mean.numpy(), every.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), every.var(0), rtol=1e-5)
    assert norm.count.item() == 38
    expected = (every - every.mean(0)) / np.sqrt(every.var(0) + 1e-2)
    np.testing.assert_allclose(norm(torch.cat(batches)).numpy(), expected, rtol=1e-4, atol=1e-5)


def test_reduce_merges_another_ranks_moments():
    gen = torch.Generator().manual_seed(1)
    mine, theirs = torch.randn(6, 2, 3, generator=gen), torch.randn(9, 3, generator=gen) + 1
    t = theirs.double()
    other = torch.cat((t.new_full((1,), 9), t.sum(0), t.square().sum(0)))
    norm = RunningNormalizer(3)
    norm.update(mine, reduce=lambda m: m + other)
    every = torch.cat((mine.reshape(-1, 3), theirs)).double()
    torch.testing.assert_close(norm.mean.double(), every.mean(0), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(
        norm.var.double(), every.var(0, unbiased=False), rtol=1e-5, atol=1e-6
    )


def test_model_inputs_are_normalized_and_saved():
    torch.manual_seed(0)
    model = BehaviorWorldModel(SMALL)
    window = torch.randn(20, SMALL.window_dim) * 3 + 1
    model.encoder.normalizer.update(window)
    norm = model.encoder.normalizer
    expected = model.encoder.encoder((window - norm.mean) / torch.sqrt(norm.var + norm.eps))
    torch.testing.assert_close(model.encode(window), expected)
    fresh = BehaviorWorldModel(SMALL)
    fresh.load_state_dict(model.state_dict())
    torch.testing.assert_close(fresh.encode(window), model.encode(window))
