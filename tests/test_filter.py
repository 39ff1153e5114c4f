"""The filter against Eq. (3) and (4) written out independently, one sample at a time."""

import math

import numpy as np
import pytest
import torch

from bwm.filter import FilterCfg, mahalanobis_sq, retract

D, K = 64, 4


def reference(z, w, mu, ls, r):
    """Eq. (3) and (4) for one sample in NumPy float64."""
    ls = np.clip(ls, -3.0, 10.0)
    sigma = np.exp(ls)
    scores, m2s = [], []
    for k in range(len(w)):
        terms = ((z - mu[k]) / sigma[k]) ** 2 + 2 * ls[k] + math.log(2 * math.pi)
        scores.append(math.log(w[k] + 1e-10) - terms.sum() / (2 * len(z)))
        m2s.append((((z - mu[k]) / sigma[k]) ** 2).sum())
    k = int(np.argmax(scores))
    fired = m2s[k] > r**2
    z_star = mu[k] + math.sqrt(r**2 / m2s[k]) * (z - mu[k]) if fired else z
    return z_star, k, m2s[k], fired


def random_case(batch: int, seed: int, dtype=torch.float64):
    gen = torch.Generator().manual_seed(seed)
    mu = torch.randn(batch, K, D, generator=gen, dtype=dtype)
    ls = 0.5 * torch.randn(batch, K, D, generator=gen, dtype=dtype)
    w = torch.softmax(2 * torch.randn(batch, K, generator=gen, dtype=dtype), -1)
    # Commands near one component at per-sample scales, so some fire and some do not.
    scale = torch.logspace(-1.5, 0.3, batch, dtype=dtype)[:, None]
    z = mu[:, 1] + scale * torch.randn(batch, D, generator=gen, dtype=dtype)
    return z, w, mu, ls


def check_against_reference(z, w, mu, ls, r) -> None:
    got = retract(z, w, mu, ls, r)
    r_per = np.broadcast_to(np.asarray(r.numpy() if torch.is_tensor(r) else r), (z.shape[0],))
    for b in range(z.shape[0]):
        z_star, k, m2, fired = reference(
            z[b].numpy(), w[b].numpy(), mu[b].numpy(), ls[b].numpy(), float(r_per[b])
        )
        assert got.k[b].item() == k
        assert bool(got.fired[b]) == fired
        np.testing.assert_allclose(got.m2[b].item(), m2, rtol=1e-10)
        np.testing.assert_allclose(got.z[b].numpy(), z_star, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("r_safe", [0.5, 3.0, math.inf])
def test_random_batches_match_the_equations(r_safe: float) -> None:
    z, w, mu, ls = random_case(64, seed=0)
    check_against_reference(z, w, mu, ls, r_safe)


def test_random_batches_fire_sometimes_at_the_deployed_radius() -> None:
    z, w, mu, ls = random_case(64, seed=0)
    fired = retract(z, w, mu, ls, 3.0).fired
    assert 0 < fired.sum() < 64


def test_per_env_radius() -> None:
    z, w, mu, ls = random_case(32, seed=1)
    r = torch.tensor([0.5, 3.0, math.inf, 0.0] * 8, dtype=torch.float64)
    check_against_reference(z, w, mu, ls, r)


def test_degenerate_mixtures() -> None:
    z, w, mu, ls = random_case(16, seed=2)
    mu[:4] = mu[:4, :1]  # identical components: ties go to the first, as np.argmax
    ls[:4] = ls[:4, :1]
    ls[4:8] = -10.0  # collapsed heads are clamped to -3
    ls[8:12] = 20.0  # exploded heads are clamped to 10
    w[12:] = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)  # all mass on one
    check_against_reference(z, w, mu, ls, 3.0)


def test_one_zero_weight_matches_the_equations() -> None:
    z, w, mu, ls = random_case(16, seed=3)
    w[:, 1] = 0.0  # z was drawn around component 1
    w = w / w.sum(-1, keepdim=True)
    check_against_reference(z, w, mu, ls, 3.0)


@pytest.mark.parametrize("r_safe", [0.5, 3.0])
def test_retracted_commands_land_on_the_ellipsoid(r_safe: float) -> None:
    z, w, mu, ls = random_case(64, seed=4)
    got = retract(z, w, mu, ls, r_safe)
    idx = got.k[:, None, None].expand(-1, 1, D)
    mu_k, ls_k = mu.gather(1, idx)[:, 0], ls.clamp(-3, 10).gather(1, idx)[:, 0]
    m2_star = mahalanobis_sq(got.z, mu_k, ls_k)
    assert got.fired.any()
    np.testing.assert_allclose(m2_star[got.fired].numpy(), r_safe**2, atol=1e-5, rtol=0)
    assert (m2_star[~got.fired] <= r_safe**2).all()


def test_float32_lands_on_the_ellipsoid() -> None:
    z, w, mu, ls = random_case(64, seed=5, dtype=torch.float32)
    got = retract(z, w, mu, ls, 3.0)
    idx = got.k[:, None, None].expand(-1, 1, D)
    m2_star = mahalanobis_sq(
        got.z.double(),
        mu.gather(1, idx)[:, 0].double(),
        ls.clamp(-3, 10).gather(1, idx)[:, 0].double(),
    )
    np.testing.assert_allclose(m2_star[got.fired].numpy(), 9.0, rtol=1e-5)


def test_zero_radius_retracts_to_the_mean_and_infinite_is_a_no_op() -> None:
    z, w, mu, ls = random_case(16, seed=6)
    to_mean = retract(z, w, mu, ls, 0.0)
    assert to_mean.fired.all()
    torch.testing.assert_close(to_mean.z, mu[torch.arange(16), to_mean.k], rtol=0, atol=0)
    unchanged = retract(z, w, mu, ls, math.inf)
    assert not unchanged.fired.any()
    assert torch.equal(unchanged.z, z)


def test_leading_dimensions_are_batched() -> None:
    z, w, mu, ls = random_case(12, seed=7)
    flat = retract(z, w, mu, ls, 1.0)
    nested = retract(
        z.view(3, 4, D), w.view(3, 4, K), mu.view(3, 4, K, D), ls.view(3, 4, K, D), 1.0
    )
    for a, b in zip(flat, nested, strict=True):
        assert torch.equal(a, b.reshape(a.shape))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("r_safe", [0.0, 0.5, 3.0, 1e200, math.inf])
def test_extreme_inputs_never_give_nan_or_inf(dtype: torch.dtype, r_safe: float) -> None:
    z, w, mu, ls = random_case(10, seed=8, dtype=dtype)
    z[0], z[1, ::2] = 1e30, -1e30
    ls[2], ls[3] = 1e4, -1e4
    w[4] = 0.0
    mu[5] = z[5]  # M^2 = 0 for every component
    z[6, 0], z[7, 1], z[8, 2] = math.nan, math.inf, -math.inf
    mu[9, 0, 0], ls[9, 1, 0], w[9, 2] = math.inf, math.nan, math.nan
    got = retract(z, w, mu, ls, r_safe)
    assert torch.isfinite(got.z).all()
    assert torch.isfinite(got.m2).all()
    assert ((got.k >= 0) & (got.k < K)).all()
    assert not got.fired[5]  # a command exactly at every mean is in distribution at any radius


def test_config_defaults_and_validation() -> None:
    cfg = FilterCfg()
    assert (cfg.r_safe, cfg.log_sigma_min, cfg.log_sigma_max) == (3.0, -3.0, 10.0)
    assert FilterCfg(r_safe=math.inf).r_safe == math.inf
    for bad in ({"r_safe": -1.0}, {"r_safe": math.nan}, {"log_sigma_min": 10.0}):
        with pytest.raises(ValueError):
            FilterCfg(**bad)
