"""Causality, window, receptive field and episode boundaries, checked bit for bit."""

import torch

from bwm.model import BehaviorWorldModel, ModelCfg
from bwm.model.transformer import attend_one_query

T = 200


def model_with(num_layers: int) -> BehaviorWorldModel:
    torch.manual_seed(0)
    cfg = ModelCfg(
        d_model=16,
        num_heads=2,
        num_layers=num_layers,
        ffn_dim=32,
        encoder_hidden=(16,),
        decoder_hidden=(16,),
    )
    # float64: the influence of a token 186 frames back through six layers is ~(1/32)^6.
    return BehaviorWorldModel(cfg).double()


def sequence() -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(3)
    s = torch.randn(1, T, 67, generator=gen, dtype=torch.float64)
    a = torch.randn(1, T, 29, generator=gen, dtype=torch.float64)
    z = torch.randn(1, T, 64, generator=gen, dtype=torch.float64)
    return s, a, z, torch.zeros(1, T, dtype=torch.bool)


def outputs_after_perturbing(model, frame: int | None, start=None) -> torch.Tensor:
    s, a, z, episode_start = sequence()
    if start is not None:
        episode_start[0, start] = True
    if frame is not None:
        s[0, frame] += 5.0
        z[0, frame] -= 5.0
    with torch.no_grad():
        out = model.forward_sequence(s, a, z, episode_start)
    return torch.cat((out.action_mean, out.next_state, out.mu.flatten(-2)), dim=-1)[0]


def test_later_inputs_never_reach_earlier_tokens() -> None:
    model = model_with(6)
    base, moved = outputs_after_perturbing(model, None), outputs_after_perturbing(model, 150)
    assert torch.equal(moved[:150], base[:150])
    assert not torch.equal(moved[150], base[150])


def test_receptive_field_of_six_layers_is_187_frames() -> None:
    model = model_with(6)
    query = T - 1
    base = outputs_after_perturbing(model, None)[query]
    for lag in (187, 190, query):
        assert torch.equal(outputs_after_perturbing(model, query - lag)[query], base), lag
    for lag in (186, 100, 1):
        assert not torch.equal(outputs_after_perturbing(model, query - lag)[query], base), lag


def test_one_layer_sees_exactly_its_32_frame_window() -> None:
    model = model_with(1)
    query = 120
    base = outputs_after_perturbing(model, None)[query]
    assert torch.equal(outputs_after_perturbing(model, query - 32)[query], base)
    assert not torch.equal(outputs_after_perturbing(model, query - 31)[query], base)


def test_nothing_before_the_episode_start_is_seen() -> None:
    model = model_with(6)
    start = 100
    base = outputs_after_perturbing(model, None, start=start)
    assert torch.equal(
        outputs_after_perturbing(model, start - 1, start=start)[start:], base[start:]
    )
    inside = outputs_after_perturbing(model, start, start=start)
    assert not torch.equal(inside[T - 1], base[T - 1])


def test_one_query_attention_equals_sdpa() -> None:
    gen = torch.Generator().manual_seed(5)
    b, w, h, dh = 7, 32, 4, 16
    q = torch.randn(b, 1, h, dh, generator=gen, dtype=torch.float64)
    k = torch.randn(b, w, h, dh, generator=gen, dtype=torch.float64)
    v = torch.randn(b, w, h, dh, generator=gen, dtype=torch.float64)
    valid = torch.rand(b, w, generator=gen) < 0.5
    valid[0] = False
    valid[0, 3] = True  # a fresh episode: its own key only
    valid[1] = True
    expected = torch.nn.functional.scaled_dot_product_attention(
        q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2), attn_mask=valid[:, None, None]
    ).transpose(1, 2)
    out = attend_one_query(q, k, v, valid)
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(out[0], v[0, 3:4], rtol=0, atol=1e-12)
