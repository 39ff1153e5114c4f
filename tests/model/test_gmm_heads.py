import math

import numpy as np
import pytest
import torch
from scipy.stats import norm

from bwm.model.heads import action_log_prob, gmm_log_prob


def direct_mixture_log_density(z, w, mu, sigma) -> float:
    density = sum(w[k] * np.prod(norm.pdf(z, mu[k], sigma[k])) for k in range(len(w)))
    return math.log(density)


def test_matches_a_direct_mixture_density() -> None:
    gen = torch.Generator().manual_seed(0)
    batch, k, d = 32, 4, 8
    z = torch.randn(batch, d, generator=gen, dtype=torch.float64)
    logits = 2 * torch.randn(batch, k, generator=gen, dtype=torch.float64)
    mu = torch.randn(batch, k, d, generator=gen, dtype=torch.float64)
    log_sigma = 0.5 * torch.randn(batch, k, d, generator=gen, dtype=torch.float64)
    got = gmm_log_prob(z, logits, mu, log_sigma)
    w = torch.softmax(logits, -1).numpy()
    expected = [
        direct_mixture_log_density(z[b].numpy(), w[b], mu[b].numpy(), log_sigma[b].exp().numpy())
        for b in range(batch)
    ]
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-10, atol=1e-10)


def test_log_weights_and_logits_agree() -> None:
    gen = torch.Generator().manual_seed(1)
    z, mu, ls = torch.randn(5, 3, generator=gen), torch.randn(5, 4, 3), torch.zeros(5, 4, 3)
    logits = torch.randn(5, 4, generator=gen)
    log_w = torch.log_softmax(logits, -1)
    torch.testing.assert_close(gmm_log_prob(z, logits, mu, ls), gmm_log_prob(z, log_w, mu, ls))


def test_stable_far_from_every_component() -> None:
    # Densities underflow to 0 here; log-sum-exp keeps the log finite and exact.
    z = torch.full((1, 64), 1e3)
    mu = torch.zeros(1, 4, 64)
    ls = torch.full((1, 4, 64), -3.0)
    got = gmm_log_prob(z, torch.zeros(1, 4), mu, ls)
    expected = -0.5 * 64 * (1e3 / math.exp(-3.0)) ** 2 + 3.0 * 64 - 32 * math.log(2 * math.pi)
    assert torch.isfinite(got).all()
    assert got.item() == pytest.approx(expected, rel=1e-6)


def test_action_log_prob_matches_scipy() -> None:
    gen = torch.Generator().manual_seed(2)
    a, mean = torch.randn(6, 29, generator=gen, dtype=torch.float64), torch.zeros(6, 29).double()
    log_std = torch.linspace(-1, 1, 29, dtype=torch.float64)
    expected = norm.logpdf(a.numpy(), 0.0, log_std.exp().numpy()).sum(-1)
    np.testing.assert_allclose(action_log_prob(a, mean, log_std).numpy(), expected, rtol=1e-12)
