import pytest
import torch

from bwm.model.fsq import fsq, fsq_bound


@pytest.mark.parametrize("levels", [5, 8, 32])
def test_levels_per_dimension_over_a_dense_sweep(levels: int) -> None:
    z = torch.linspace(-20.0, 20.0, 400_001, dtype=torch.float64)
    codes = torch.unique(fsq(z, levels))
    assert codes.numel() == levels
    # Codes are integers divided by L // 2: even L has one more negative level.
    ints = codes * (levels // 2)
    torch.testing.assert_close(ints, torch.round(ints))
    assert ints.min() == -(levels // 2)
    assert ints.max() == (levels - 1) - levels // 2


def test_32_levels_span_minus_one_to_fifteen_sixteenths() -> None:
    z = torch.linspace(-20.0, 20.0, 100_001)
    codes = fsq(z, 32)
    assert codes.min() == -1.0
    assert codes.max() == 15.0 / 16.0


@pytest.mark.parametrize("levels", [5, 8, 32])
def test_zero_maps_to_zero(levels: int) -> None:
    assert fsq(torch.zeros(3, 64), levels).eq(0).all()


def test_rounding_has_identity_gradient() -> None:
    gen = torch.Generator().manual_seed(0)
    z = (3 * torch.randn(256, 64, generator=gen, dtype=torch.float64)).requires_grad_()
    upstream = torch.randn(256, 64, generator=gen, dtype=torch.float64)
    (grad_q,) = torch.autograd.grad((fsq(z, 32) * upstream).sum(), z)
    (grad_b,) = torch.autograd.grad((fsq_bound(z, 32) / 16 * upstream).sum(), z)
    torch.testing.assert_close(grad_q, grad_b, rtol=0, atol=0)


def test_gradient_at_zero_matches_the_bound_slope() -> None:
    # half_l (1 - tanh^2(shift)) / 16 = 0.9687 (building-blocks.md section 1).
    z = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    fsq(z, 32).sum().backward()
    assert z.grad is not None
    assert abs(z.grad.item() - 0.9687) < 1e-4
