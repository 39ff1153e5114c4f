import torch

from bwm.model import BehaviorWorldModel, BWMOutput, Critic, bwm_paper


def expected_shapes(lead: tuple[int, ...]) -> dict[str, tuple[int, ...]]:
    return {
        "action_mean": (*lead, 29),
        "action_log_std": (*lead, 29),
        "next_state": (*lead, 67),
        "logits": (*lead, 4),
        "weights": (*lead, 4),
        "mu": (*lead, 4, 64),
        "log_sigma": (*lead, 4, 64),
    }


def test_paper_config_shapes_step_and_sequence() -> None:
    torch.manual_seed(0)
    model = BehaviorWorldModel(bwm_paper())
    b, t = 2, 5
    z = model.encode(torch.randn(b, t, 440))
    assert z.shape == (b, t, 64)
    assert model.encode(torch.randn(b, 440)).shape == (b, 64)
    seq = model.forward_sequence(
        torch.randn(b, t, 67), torch.randn(b, t, 29), z, torch.zeros(b, t, dtype=torch.bool)
    )
    out, cache = model.step(torch.randn(b, 67), torch.randn(b, 29), z[:, 0])
    for name, shape in expected_shapes((b, t)).items():
        assert getattr(seq, name).shape == shape, name
    for name, shape in expected_shapes((b,)).items():
        assert getattr(out, name).shape == shape, name
    assert cache.k.shape == (b, 6, 32, 4, 64)
    assert cache.valid.shape == (b, 32)
    assert set(BWMOutput._fields) == set(expected_shapes(()))


def test_mixture_weights_are_probabilities() -> None:
    torch.manual_seed(0)
    model = BehaviorWorldModel(bwm_paper())
    out, _ = model.step(torch.randn(3, 67), torch.randn(3, 29), torch.randn(3, 64))
    torch.testing.assert_close(out.weights.sum(-1), torch.ones(3))
    torch.testing.assert_close(out.weights, torch.softmax(out.logits, -1))


def test_action_log_std_is_state_independent_and_learned() -> None:
    torch.manual_seed(0)
    model = BehaviorWorldModel(bwm_paper())
    out, _ = model.step(torch.randn(3, 67), torch.randn(3, 29), torch.randn(3, 64))
    assert torch.equal(out.action_log_std[0], out.action_log_std[2])
    out.action_log_std.sum().backward()
    assert model.heads.action_log_std.grad is not None


def test_critic_maps_privileged_observation_to_value() -> None:
    critic = Critic(123, bwm_paper())
    assert critic(torch.randn(7, 123)).shape == (7,)
    assert critic(torch.randn(2, 5, 123)).shape == (2, 5)
