import dataclasses

import pytest

from bwm.model.config import ModelCfg, bwm_paper


def test_paper_sizes() -> None:
    cfg = bwm_paper()
    assert cfg.input_dim == 160
    assert cfg.gmm_dim == 516
    assert cfg.receptive_field == 187
    assert cfg.head_dim == 64
    assert cfg.latent_dim // cfg.num_tokens == 32


def test_preset_returns_fresh_equal_objects() -> None:
    assert bwm_paper() == bwm_paper()
    assert bwm_paper() is not bwm_paper()


def test_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        bwm_paper().d_model = 128  # type: ignore[misc]


@pytest.mark.parametrize(
    "change",
    [
        {"d_model": 250},  # not divisible by 4 heads
        {"d_model": 12, "num_heads": 4},  # head size 3 is odd: RoPE needs pairs
        {"latent_dim": 63},  # does not split into 2 tokens
        {"fsq_levels": 1},
        {"num_layers": 0},
        {"encoder_hidden": (512, 0)},
        {"rope_base": 1.0},
        {"init_action_log_std": float("nan")},
    ],
)
def test_rejects_inconsistent_values(change: dict) -> None:
    with pytest.raises(ValueError):
        ModelCfg(**change)
