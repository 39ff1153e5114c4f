"""The checkpoint shipped in the package: found by its alias, small, and it acts."""

from __future__ import annotations

import torch

from bwm.checkpoint import PRETRAINED, load_checkpoint, load_network, resolve_checkpoint
from bwm.model import BehaviorWorldModel


def test_pretrained_alias_names_one_small_bwm_checkpoint():
    path = resolve_checkpoint(PRETRAINED)
    assert path.is_file() and path.stat().st_size < 25 * 2**20
    ck = load_checkpoint(PRETRAINED)
    assert ck["train_cfg"].policy == "bwm" and ck["samples"] > 0
    assert "optimizer" not in ck  # a shipped student, not a run to resume


def test_pretrained_acts_finitely_through_the_deployed_step():
    from bwm.controller import Controller

    cfg, model = load_network(PRETRAINED)
    assert isinstance(model, BehaviorWorldModel)
    ctrl = Controller(model, float("inf"), num_envs=2)
    m = cfg.model
    for _ in range(3):
        res = ctrl.step(torch.zeros(2, m.window_dim), torch.zeros(2, m.state_dim))
    assert res.action.shape == (2, m.action_dim) and torch.isfinite(res.action).all()


def test_evaluation_accepts_the_alias():
    from bwm.cli.eval_setup import policy_factory

    policy = policy_factory(PRETRAINED, 3.0)(2)
    assert policy.name.startswith("pretrained")
