"""Full-length rollouts on a standing reference, and checkpoints of both policies.

With PD targets held at the default pose the G1 stands for about a second and then falls
forward: its PD gains (10 Hz natural frequency) are far softer than the ~240 Nm/rad an ankle
would need to hold 35 kg upright passively. That gives a known answer on both sides: a short
clip succeeds, a long one fails, and the long one is still scored to its end.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tests.small_model import SMALL

from bwm.env.config import eval_cfg
from bwm.env.env import TrackingEnv
from bwm.eval.rollout import EvalCfg, evaluate, rollout_batch, score
from bwm.motion.corpus import ClipEntry, Corpus, save_corpus
from bwm.motion.io import write_npz
from bwm.motion.motion import Motion


class HoldDefault:
    """PD targets at the default pose: action 0."""

    def reset(self, mask):
        pass

    def act(self, obs):
        n = obs.state.shape[0]
        return torch.zeros(n, 29), torch.zeros(n, dtype=torch.bool), torch.zeros(n)


def _still(g1, frames: int, name: str) -> Motion:
    root = np.tile([0.0, 0.0, g1.default_root_height_m], (frames, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    joints = np.tile(g1.default_joint_pos_rad, (frames, 1))
    return Motion(
        name=name,
        fps=50.0,
        root_pos_w=root,
        root_quat_w=quat,
        joint_pos=joints,
        joint_names=g1.joint_names,
    )


@pytest.fixture(scope="module")
def still_corpus(g1, g1_model, tmp_path_factory):
    root = tmp_path_factory.mktemp("still")
    clips = []
    for name, frames in (("short", 40), ("long", 150)):
        write_npz(root / f"{name}.npz", _still(g1, frames, name), g1_model)
        clips.append(
            ClipEntry(
                name=name,
                motion=f"{name}.npz",
                num_frames=frames,
                duration_s=(frames - 1) / 50,
                label="flat",
            )
        )
    corpus = Corpus(root=root, robot="g1", clips=tuple(clips))
    save_corpus(corpus, root / "manifest.json")
    return corpus


def test_a_fall_fails_the_clip_which_is_still_scored_to_its_end(still_corpus):
    env = TrackingEnv(eval_cfg(), still_corpus, 2)
    data = rollout_batch(env, HoldDefault(), torch.tensor([0, 1]), fallen=False)
    assert data["valid"].sum(1).tolist() == [39, 149]
    short, long = score(data, fallen=False, hold_frames=100)
    assert short["success"] == 1.0 and short["mpkpe_mm"] < 50.0
    assert long["success"] == 0.0 and long["frames"] == 149
    # The fall shows in the error averaged over the whole clip, not only up to the fall.
    assert long["root_pos_mm"] > 4 * short["root_pos_mm"]
    first_fail = int(data["failed"][1].float().argmax())
    assert 40 < first_fail < 120 and data["failed"][1, first_fail:].all()
    # On the Fall split, tracking to the end for the hold time counts, a fall at the end not.
    assert [r["success"] for r in score(data, True, 30)] == [1.0, 0.0]


def test_checkpoints_of_both_policies_evaluate(still_corpus, tmp_path):
    from bwm.model import ModelCfg
    from bwm.train.config import TrainCfg
    from bwm.train.run import build_runner

    small = dataclasses.replace(SMALL, attn_window=ModelCfg().attn_window, critic_hidden=(64,))
    for policy in ("bwm", "mlp"):
        cfg = TrainCfg(
            policy=policy,
            num_envs=4,
            iterations=1,
            out_dir=tmp_path / policy,
            save_interval=1,
            progress=False,
            model=small,
            mlp_hidden=(64,),
        )
        build_runner(cfg, corpus=still_corpus).learn()
    rows = evaluate(tmp_path / "bwm" / "latest.pt", still_corpus, False, EvalCfg(workers=1))
    assert sorted(r["clip"] for r in rows) == ["long", "short"]
    assert all(r["fire_rate"] > 0 for r in rows)  # untrained mixtures: the filter works hard
    off = evaluate(
        tmp_path / "bwm" / "latest.pt", still_corpus, False, EvalCfg(workers=1, r_safe=float("inf"))
    )
    assert all(r["fire_rate"] == 0 for r in off)
    mlp = evaluate(
        tmp_path / "mlp" / "latest.pt", still_corpus, True, EvalCfg(workers=2, batch_envs=1)
    )
    assert len(mlp) == 2 and all("MLP" in r["policy"] for r in mlp)


def test_ray_backend_says_how_to_install_it(still_corpus, tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    from bwm.errors import BwmInputError

    with pytest.raises(BwmInputError, match=r"pip install 'bwm\[ray\]'"):
        evaluate(tmp_path / "x.pt", still_corpus, False, EvalCfg(backend="ray"))
