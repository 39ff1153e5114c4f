"""Damaged checkpoints: each is loaded or refused with `BwmInputError`, never another error."""

from __future__ import annotations

import numpy as np
import pytest
from tests.small_model import SMALL

from bwm.checkpoint import load_network, save_checkpoint
from bwm.errors import BwmInputError
from bwm.model import BehaviorWorldModel
from bwm.train.config import TrainCfg

CASES = 48


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("ckpt") / "small.pt"
    weights = {f"model.{k}": v for k, v in BehaviorWorldModel(SMALL).state_dict().items()}
    save_checkpoint(path, {"policy": weights, "train_cfg": TrainCfg(model=SMALL)})
    return path.read_bytes()


def _damage(data: bytes, index: int) -> bytes:
    rng = np.random.default_rng([index, 99])
    out = bytearray(data)
    kind = index % 3
    if kind == 0:  # flips anywhere: headers, the pickled config, tensor bytes
        for _ in range(int(rng.integers(1, 6))):
            out[int(rng.integers(len(out)))] ^= 1 << int(rng.integers(8))
    elif kind == 1:
        out = out[: int(rng.integers(len(out)))]
    else:
        at = int(rng.integers(len(out)))
        out[at : at + 32] = rng.bytes(32)
    return bytes(out)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("index", range(CASES))
def test_damaged_checkpoint_is_loaded_or_refused(clean, index, tmp_path):
    path = tmp_path / "damaged.pt"
    path.write_bytes(_damage(clean, index))
    try:
        cfg, module = load_network(path)
    except BwmInputError as exc:
        assert str(path) in str(exc) and "Fix:" in str(exc)
        return
    assert isinstance(module, BehaviorWorldModel) and cfg.policy == "bwm"
