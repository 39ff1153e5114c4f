"""The exported ONNX step against the torch controller over 200 steps with resets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tests.small_model import SMALL

from bwm.controller import Controller, InvalidateReason
from bwm.deploy.export import INPUT_NAMES, deployment_metadata, export_onnx
from bwm.filter import FilterCfg
from bwm.model import BehaviorWorldModel

ort = pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def exported(tmp_path_factory, g1):
    torch.manual_seed(0)
    model = BehaviorWorldModel(SMALL).eval()
    meta = deployment_metadata(g1, SMALL, FilterCfg(), 50.0, 10)
    path = export_onnx(model, tmp_path_factory.mktemp("onnx") / "step.onnx", meta)
    return model, path, meta


def test_metadata_is_attached(exported):
    import onnx

    _, path, meta = exported
    props = {p.key: json.loads(p.value) for p in onnx.load(str(path)).metadata_props}
    assert props["joint_names"] == meta["joint_names"] and len(props["joint_names"]) == 29
    assert props["control_hz"] == 50.0 and props["r_safe_default"] == 3.0
    assert props["action_scale"] == meta["action_scale"]


def test_onnx_matches_the_controller_over_200_steps_with_resets(exported):
    model, path, _ = exported
    session = ort.InferenceSession(str(path))
    b, gen = 3, torch.Generator().manual_seed(1)
    ctrl = Controller(model, FilterCfg(r_safe=1.0), num_envs=b)
    state = {n: v.numpy() for n, v in zip(INPUT_NAMES[3:8], ctrl.cache.to_tuple(), strict=True)}
    state |= {
        "mix_weights": ctrl.mixture.weights.numpy(),
        "mix_mu": ctrl.mixture.mu.numpy(),
        "mix_log_sigma": ctrl.mixture.log_sigma.numpy(),
    }
    has_mixture = np.zeros(b, dtype=bool)
    prev_action = np.zeros((b, 29), dtype=np.float32)
    worst = 0.0
    fired = 0
    for t in range(200):
        window = torch.randn(b, 440, generator=gen)
        s = torch.randn(b, 67, generator=gen)
        reset = (torch.rand(b, generator=gen) < 0.05) | (t == 0)
        switch = torch.rand(b, generator=gen) < 0.05
        ctrl.reset(reset)
        ctrl.invalidate(switch & ~reset, InvalidateReason.BEHAVIOUR_SWITCH)
        ref = ctrl.step(window, s)
        feeds = {
            "window": window.numpy(),
            "state": s.numpy(),
            "prev_action": prev_action,
            **state,
            "has_mixture": has_mixture & ~switch.numpy(),
            "reset": reset.numpy(),
            "r_safe": np.full(b, 1.0, dtype=np.float32),
        }
        out = dict(
            zip([o.name for o in session.get_outputs()], session.run(None, feeds), strict=True)
        )
        worst = max(worst, float(np.abs(out["action"] - ref.action.numpy()).max()))
        np.testing.assert_array_equal(out["fired"], ref.fired.numpy())
        fired += int(out["fired"].sum())
        prev_action = out["action"]
        state = {k[4:]: out[k] for k in out if k.startswith("new_")}
        has_mixture = np.ones(b, dtype=bool)
    assert worst < 1e-4
    assert fired > 0  # the filter path was exercised, not only pass-through


def test_a_trained_checkpoint_loads_without_the_critic(tmp_path):
    from tests.train.test_runner import _cfg, _runner

    from bwm.deploy.checkpoint import load_bwm
    from bwm.errors import BwmInputError

    runner = _runner(_cfg(tmp_path, "bwm", iterations=1, save_interval=1))
    runner.learn()
    model = load_bwm(tmp_path / "run" / "latest.pt")
    ours = runner.policy.model.state_dict()
    assert all(torch.equal(ours[k], v) for k, v in model.state_dict().items())
    mlp = _runner(_cfg(tmp_path / "mlp", "mlp", iterations=1, save_interval=1))
    mlp.learn()
    with pytest.raises(BwmInputError, match="not the BWM"):
        load_bwm(tmp_path / "mlp" / "run" / "latest.pt")
