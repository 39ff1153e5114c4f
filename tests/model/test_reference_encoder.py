import torch

from bwm.model.config import ModelCfg
from bwm.model.encoder import (
    ReferenceEncoder,
    masked_mean,
    reference_losses,
    reference_losses_per_sample,
)
from bwm.model.fsq import fsq


def small_encoder() -> ReferenceEncoder:
    torch.manual_seed(0)
    return ReferenceEncoder(ModelCfg(encoder_hidden=(32,), decoder_hidden=(32,)))


def test_per_sample_losses_are_mean_squared_errors() -> None:
    enc = small_encoder()
    window = torch.randn(4, 3, 440)
    z = enc(window + 0.1)
    recon, cycle = reference_losses_per_sample(enc, z, window)
    assert recon.shape == cycle.shape == (4, 3)
    decoded = enc.decoder(fsq(z, 32))
    torch.testing.assert_close(recon, (decoded - window).square().mean(-1))
    torch.testing.assert_close(cycle, (enc(decoded) - z).square().mean(-1))


def test_mask_excludes_samples() -> None:
    enc = small_encoder()
    window = torch.randn(6, 440)
    mask = torch.tensor([True, True, False, True, False, True])
    z = enc(window)
    l_recon, l_cycle = reference_losses(enc, z, window, mask)
    r, c = reference_losses_per_sample(enc, z, window)
    torch.testing.assert_close(l_recon, r[mask].mean())
    torch.testing.assert_close(l_cycle, c[mask].mean())


def test_masked_mean_of_nothing_is_zero() -> None:
    assert masked_mean(torch.ones(3), torch.zeros(3, dtype=torch.bool)).item() == 0.0


def test_cycle_target_is_detached() -> None:
    # d L_cycle / d z_raw flows only through the reconstruction path, not through the target.
    enc = small_encoder()
    window = torch.randn(5, 440)
    z = enc(window).detach().requires_grad_()
    _, cycle = reference_losses_per_sample(enc, z, window)
    (grad,) = torch.autograd.grad(cycle.sum(), z)
    target = z.detach().clone()
    z2 = z.detach().clone().requires_grad_()
    through_recon = (enc(enc.decoder(fsq(z2, 32))) - target).square().mean(-1)
    (expected,) = torch.autograd.grad(through_recon.sum(), z2)
    torch.testing.assert_close(grad, expected)


def test_both_losses_train_the_decoder() -> None:
    enc = small_encoder()
    window = torch.randn(5, 440)
    l_recon, l_cycle = reference_losses(enc, enc(window), window)
    (0.01 * l_recon + l_cycle).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in enc.decoder.parameters())
