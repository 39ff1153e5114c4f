"""The deployed step: order of 3.4, pass-through rules, runtime radius, cache handling."""

import dataclasses
import math

import pytest
import torch
from tests.small_model import SMALL

from bwm.controller import Controller, InvalidateReason
from bwm.filter import FilterCfg, retract
from bwm.model import BehaviorWorldModel, ModelCfg

B = 3


@pytest.fixture
def model() -> BehaviorWorldModel:
    torch.manual_seed(0)
    cfg = dataclasses.replace(
        SMALL, attn_window=ModelCfg().attn_window, encoder_hidden=(32,), decoder_hidden=(32,)
    )
    return BehaviorWorldModel(cfg).double()


def frames(n: int, seed: int = 0) -> list[tuple[torch.Tensor, torch.Tensor]]:
    gen = torch.Generator().manual_seed(seed)
    return [
        (torch.randn(B, 440, generator=gen).double(), torch.randn(B, 67, generator=gen).double())
        for _ in range(n)
    ]


def test_first_step_passes_through(model) -> None:
    ctl = Controller(model, 0.0, B)  # radius 0 would move every command to a mean
    ((window, state),) = frames(1)
    r = ctl.step(window, state)
    assert not r.fired.any()
    assert r.passed_through.all()
    assert torch.equal(r.z_filtered, r.z_raw)
    assert torch.equal(r.z_raw, model.encode(window))
    assert torch.equal(r.m2, torch.zeros(B, dtype=torch.float64))


def test_second_step_is_filtered_against_the_mixture_of_the_first(model) -> None:
    ctl = Controller(model, FilterCfg(r_safe=0.5), B)
    (w1, s1), (w2, s2) = frames(2)
    r1 = ctl.step(w1, s1)
    cache1 = ctl.cache.clone()
    r2 = ctl.step(w2, s2)
    by_hand = retract(model.encode(w2), r1.out.weights, r1.out.mu, r1.out.log_sigma, 0.5)
    assert by_hand.fired.all()  # the case exercises the retraction
    assert torch.equal(r2.z_filtered, by_hand.z)
    assert torch.equal(r2.fired, by_hand.fired)
    assert torch.equal(r2.m2, by_hand.m2)
    # Not the mixture the second step itself emits: that would leak z into its own test.
    own = retract(model.encode(w2), r2.out.weights, r2.out.mu, r2.out.log_sigma, 0.5)
    assert not torch.equal(own.z, r2.z_filtered)
    # The policy consumed the filtered command, with a_{t-1} = the first action.
    out, _ = model.step(s2, r1.action, by_hand.z, cache1)
    assert torch.equal(r2.action, out.action_mean)


def test_reset_passes_the_env_through_once_and_clears_its_cache(model) -> None:
    ctl = Controller(model, 0.5, B)
    f = frames(4)
    ctl.step(*f[0])
    ctl.step(*f[1])
    mask = torch.tensor([True, False, False])
    ctl.reset(mask)
    assert not ctl.cache.valid[0].any() and ctl.cache.pos[0] == 0
    assert ctl.cache.valid[1:].sum(-1).tolist() == [2, 2]
    assert torch.equal(ctl.last_action[0], torch.zeros(29, dtype=torch.float64))
    r = ctl.step(*f[2])
    assert r.passed_through.tolist() == [True, False, False]
    assert r.fired.tolist() == [False, True, True]
    assert torch.equal(r.z_filtered[0], r.z_raw[0])
    # Env 0 now behaves as a fresh episode: same output as a new model step on its own.
    window, state = f[2]
    alone, _ = model.step(state[:1], torch.zeros(1, 29).double(), model.encode(window[:1]))
    torch.testing.assert_close(r.action[:1], alone.action_mean, rtol=0, atol=1e-12)
    assert ctl.step(*f[3]).fired.all()  # filtered again from the next step


def test_invalidate_passes_through_but_keeps_history(model) -> None:
    ctl = Controller(model, 0.5, B)
    f = frames(3)
    ctl.step(*f[0])
    cache = ctl.cache.clone()
    mask = torch.tensor([False, True, False])
    ctl.invalidate(mask, InvalidateReason.PD_HANDOFF)
    assert ctl.last_invalidation is InvalidateReason.PD_HANDOFF
    assert torch.equal(ctl.cache.valid, cache.valid)
    r = ctl.step(*f[1])
    assert r.passed_through.tolist() == [False, True, False]
    assert r.fired.tolist() == [True, False, True]
    assert torch.equal(r.z_filtered[1], r.z_raw[1])
    assert ctl.cache.valid.sum(-1).tolist() == [2, 2, 2]


def test_radius_changes_take_effect_on_the_next_step(model) -> None:
    ctl = Controller(model, 0.5, B)
    f = frames(4)
    ctl.step(*f[0])
    assert ctl.step(*f[1]).fired.all()
    ctl.r_safe = math.inf
    r = ctl.step(*f[2])
    assert not r.fired.any() and torch.equal(r.z_filtered, r.z_raw)
    ctl.r_safe = torch.tensor([0.5, math.inf, 0.0])
    r = ctl.step(*f[3])
    assert r.fired.tolist() == [True, False, True]
    with pytest.raises(ValueError):
        ctl.r_safe = -1.0
    with pytest.raises(ValueError):
        ctl.r_safe = torch.ones(B + 1)


def test_sampled_actions_are_reproducible_and_centred_on_the_mean(model) -> None:
    f = frames(1)
    a = Controller(model, 3.0, B).step(
        *f[0], sample=True, generator=torch.Generator().manual_seed(5)
    )
    b = Controller(model, 3.0, B).step(
        *f[0], sample=True, generator=torch.Generator().manual_seed(5)
    )
    det = Controller(model, 3.0, B).step(*f[0])
    assert torch.equal(a.action, b.action)
    assert not torch.equal(a.action, det.action)
    assert torch.equal(a.out.action_mean, det.action)


def test_steps_record_no_gradient(model) -> None:
    ctl = Controller(model, 3.0, B)
    r = ctl.step(*frames(1)[0])
    assert not r.action.requires_grad and not ctl.cache.k.requires_grad


def test_a_saved_state_resumes_bit_for_bit(model) -> None:
    ctl = Controller(model, 0.5, B)
    f = frames(6)
    for window, state in f[:3]:
        ctl.step(window, state)
    saved = ctl.state()
    first = [ctl.step(*frame) for frame in f[3:]]
    ctl.load_state(saved)
    again = [ctl.step(*frame) for frame in f[3:]]
    for a, b in zip(first, again, strict=True):
        assert torch.equal(a.action, b.action)
        assert torch.equal(a.z_filtered, b.z_filtered)


def test_compiled_step_matches_eager_and_a_new_radius_does_not_recompile(model) -> None:
    from torch._dynamo.utils import counters

    eager, compiled = Controller(model, 1.0, B), Controller(model, 1.0, B, compile=True)
    compiled.warm_up()
    graphs = counters["stats"]["unique_graphs"]
    for t, (window, state) in enumerate(frames(12, seed=3)):
        if t == 6:
            eager.r_safe = compiled.r_safe = 0.5
            reset = torch.tensor([True, False, False])
            eager.reset(reset)
            compiled.reset(reset)
        a, b = eager.step(window, state), compiled.step(window, state)
        torch.testing.assert_close(b.action, a.action, rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(b.z_filtered, a.z_filtered, rtol=1e-9, atol=1e-9)
        assert torch.equal(a.fired, b.fired)
    assert compiled.r_safe == 0.5
    assert counters["stats"]["unique_graphs"] == graphs
