"""GAE, the clipped losses, the KL and the learning-rate rule against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from bwm.train.gae import compute_gae
from bwm.train.ppo import adapt_learning_rate, gaussian_kl, surrogate_loss, value_loss
from bwm.train.rollout import episode_sums, episode_totals


def test_gae_by_hand():
    # One env, three steps, the episode ends after step 1; gamma 0.9, lambda 0.5.
    r = torch.tensor([[1.0, 2.0, 3.0]])
    v = torch.tensor([[0.5, 1.0, 1.5]])
    done = torch.tensor([[False, True, False]])
    last = torch.tensor([2.0])
    adv, ret = compute_gae(r, v, done, last, gamma=0.9, lam=0.5)
    d2 = 3.0 + 0.9 * 2.0 - 1.5  # 3.3, bootstrapped from the value after the segment
    d1 = 2.0 - 1.0  # 1.0, terminal: no bootstrap
    d0 = 1.0 + 0.9 * 1.0 - 0.5  # 1.4
    a1 = d1
    a0 = d0 + 0.9 * 0.5 * a1
    torch.testing.assert_close(adv, torch.tensor([[a0, a1, d2]]))
    torch.testing.assert_close(ret, adv + v)


def test_gae_batched_equals_looped():
    g = torch.Generator().manual_seed(0)
    r, v = torch.randn(5, 24, generator=g), torch.randn(5, 24, generator=g)
    done = torch.rand(5, 24, generator=g) < 0.1
    last = torch.randn(5, generator=g)
    adv, _ = compute_gae(r, v, done, last, 0.99, 0.95)
    for i in range(5):
        a, _ = compute_gae(r[i : i + 1], v[i : i + 1], done[i : i + 1], last[i : i + 1], 0.99, 0.95)
        torch.testing.assert_close(adv[i : i + 1], a)


def test_surrogate_clips_both_ways():
    old = torch.zeros(4)
    new = torch.log(torch.tensor([0.5, 1.5, 0.5, 1.5]))
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0])
    loss, ratio = surrogate_loss(new, old, adv, clip=0.2)
    # max(-A r, -A clip(r)): [-0.5, -1.2, 0.8, 1.5] -> mean 0.15
    assert loss.item() == pytest.approx((-0.5 - 1.2 + 0.8 + 1.5) / 4)
    torch.testing.assert_close(ratio, torch.tensor([0.5, 1.5, 0.5, 1.5]))


def test_value_loss_clipped():
    loss = value_loss(torch.tensor([2.0]), torch.tensor([0.0]), torch.tensor([1.0]), clip=0.2)
    assert loss.item() == pytest.approx(max(1.0, (0.2 - 1.0) ** 2))


def test_kl_of_gaussians():
    mean0, mean1 = torch.zeros(1, 2), torch.tensor([[1.0, 0.0]])
    ls0, ls1 = torch.zeros(1, 2), torch.tensor([[0.0, math.log(2.0)]])
    # Per dim: log(s1/s0) + (s0^2 + dm^2) / (2 s1^2) - 1/2
    expected = (0 + (1 + 1) / 2 - 0.5) + (math.log(2) + 1 / 8 - 0.5)
    assert gaussian_kl(mean0, ls0, mean1, ls1).item() == pytest.approx(expected)
    assert gaussian_kl(mean0, ls0, mean0, ls0).item() == 0.0


def test_learning_rate_rule():
    assert adapt_learning_rate(1e-3, 0.05, 0.01, (1e-5, 1e-2)) == pytest.approx(1e-3 / 1.5)
    assert adapt_learning_rate(1e-3, 0.001, 0.01, (1e-5, 1e-2)) == pytest.approx(1.5e-3)
    assert adapt_learning_rate(1e-3, 0.01, 0.01, (1e-5, 1e-2)) == 1e-3
    assert adapt_learning_rate(1e-5, 1.0, 0.01, (1e-5, 1e-2)) == 1e-5
    assert adapt_learning_rate(1e-3, 1.0, None, (1e-5, 1e-2)) == 1e-3


def test_episode_sums_carry_across_segments_by_hand():
    values = torch.tensor([[1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 30.0, 40.0], [1.0, 1.0, 1.0, 1.0]])
    done = torch.tensor([[0, 1, 0, 1], [0, 0, 0, 0], [0, 1, 0, 0]], dtype=torch.bool)
    running = torch.tensor([5.0, 7.0, 0.0])
    finished, after = episode_sums(values, done, running)
    # env 0: 5+1+2 ends at step 1, then 3+4 at step 3; env 2: 1+1 ends at step 1; env 1 runs on.
    torch.testing.assert_close(finished, torch.tensor([8.0, 2.0, 7.0]))
    torch.testing.assert_close(after, torch.tensor([0.0, 107.0, 2.0]))
    # Two half segments give what the whole one gives.
    f1, mid = episode_sums(values[:, :2], done[:, :2], running)
    f2, end = episode_sums(values[:, 2:], done[:, 2:], mid)
    torch.testing.assert_close(torch.cat([f1, f2]), finished)
    torch.testing.assert_close(end, after)


def test_episode_totals_reduce_episode_sums():
    gen = torch.Generator().manual_seed(0)
    values = torch.randn(5, 7, generator=gen)
    done = torch.rand(5, 7, generator=gen) < 0.3
    running = torch.randn(5, generator=gen)
    finished, after = episode_sums(values, done, running)
    total, count, after_totals = episode_totals(values, done, running)
    assert int(count) == len(finished) > 0
    torch.testing.assert_close(total, finished.sum())
    torch.testing.assert_close(after_totals, after)
