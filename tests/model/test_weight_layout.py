"""Linear weights held input-major: same values and state_dict, contiguous (in, out) storage."""

from __future__ import annotations

import torch
from tests.small_model import SMALL
from torch import nn

from bwm.model import BehaviorWorldModel


def test_every_linear_weight_is_stored_input_major():
    model = BehaviorWorldModel(SMALL)
    linears = [m for m in model.modules() if isinstance(m, nn.Linear)]
    assert linears
    for layer in linears:
        out_f, in_f = layer.weight.shape
        assert (out_f, in_f) == (layer.out_features, layer.in_features)
        assert layer.weight.t().is_contiguous()


def test_state_dict_round_trip_and_default_layout_loads():
    torch.manual_seed(0)
    model = BehaviorWorldModel(SMALL).eval()
    # A state dict of ordinary contiguous tensors (as any other tool would save it).
    plain = {k: v.contiguous().clone() for k, v in model.state_dict().items()}
    other = BehaviorWorldModel(SMALL).eval()
    other.load_state_dict(plain)
    assert other.core.blocks[0].qkv.weight.t().is_contiguous()
    x = torch.randn(3, 5, SMALL.state_dim), torch.randn(3, 5, SMALL.action_dim)
    z = torch.randn(3, 5, SMALL.latent_dim)
    start = torch.zeros(3, 5, dtype=torch.bool)
    a = model.forward_sequence(*x, z, start).action_mean
    b = other.forward_sequence(*x, z, start).action_mean
    torch.testing.assert_close(a, b, rtol=0, atol=0)
