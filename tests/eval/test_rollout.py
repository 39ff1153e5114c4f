"""Full-length rollouts on a standing reference, and checkpoints of both policies.

With PD targets held at the default pose the G1 stands for about a second and then falls
forward: its PD gains (10 Hz natural frequency) are far softer than the ~240 Nm/rad an ankle
would need to hold 35 kg upright passively. That gives a known answer on both sides: a short
clip succeeds, a long one fails, and the long one is still scored to its end. It holds in the
training physics and in the evaluation physics alike.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tests.small_model import SMALL

from bwm.cli.eval_setup import env_factory, eval_env_cfg, make_env, policy_factory
from bwm.eval.config import EvalCfg
from bwm.eval.peers import HoldPeer
from bwm.eval.policy import PeerActor
from bwm.eval.rollout import control_dt_s, evaluate, push_schedule, rollout_batch, score
from bwm.motion.corpus import ClipEntry, Corpus, save_corpus
from bwm.motion.io import write_npz
from bwm.motion.motion import Motion
from bwm.sim.scene import eval_physics, training_physics
from bwm.state import BodyIndex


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


@pytest.mark.parametrize("physics", [training_physics, eval_physics])
def test_a_fall_fails_the_clip_which_is_still_scored_to_its_end(still_corpus, physics):
    env = make_env(eval_env_cfg(physics()), 0, still_corpus, 2)
    data = rollout_batch(env, PeerActor(HoldPeer(2)), torch.tensor([0, 1]), fallen=False)
    assert data["valid"].sum(1).tolist() == [39, 149]
    # Row k is the state after step k, against reference frame k + 1 (clamped at the clip's end).
    assert data["ref_frame"][0, :39].tolist() == list(range(1, 40))
    assert data["robot_torso_mat_w"].shape == (2, 149, 3, 3)
    ee = BodyIndex.of(env.robot)
    short, long = score(data, "standard", EvalCfg(), ee, control_dt_s(env))
    assert short["success"] == 1.0 and short["mpkpe_w_mm"] < 50.0 and short["fell"] == 0.0
    assert long["success"] == 0.0 and long["frames"] == 149 and long["fell"] == 1.0
    # The fall shows in the error averaged over the whole clip, not only up to the fall.
    assert long["root_pos_mm"] > 4 * short["root_pos_mm"]
    assert long["failed_term"] is not None and 0.8 < long["failed_at_s"] < 2.4
    # On the Fall split the last 0.6 s must pass: the short clip does, the fallen one not.
    fall = score(data, "fall", EvalCfg(recovery_hold_s=0.6), ee, control_dt_s(env))
    assert [r["success"] for r in fall] == [1.0, 0.0]


def test_pushes_knock_the_held_pose_over_sooner(still_corpus):
    cfg = EvalCfg(push_interval_s=(0.3, 0.3), push_force_n=(400.0, 400.0))
    pushes = push_schedule(39, 0.02, cfg, seed=1)
    on = (pushes.norm(dim=-1) > 0).nonzero().squeeze(-1).tolist()
    assert on == [*range(15, 20), *range(30, 35)]  # 0.1 s pushes every 0.3 s
    torch.testing.assert_close(pushes[on].norm(dim=-1), torch.full((10,), 400.0))
    assert (pushes[:, 2] == 0).all()  # horizontal
    assert push_schedule(39, 0.02, cfg, seed=1).equal(pushes)  # seeded
    env = make_env(eval_env_cfg(eval_physics()), 0, still_corpus, 1)
    ee = BodyIndex.of(env.robot)
    dt = control_dt_s(env)
    calm = score(
        rollout_batch(env, PeerActor(HoldPeer(1)), torch.tensor([0]), False),
        "standard",
        cfg,
        ee,
        dt,
    )
    data = rollout_batch(env, PeerActor(HoldPeer(1)), torch.tensor([0]), False, pushes[None])
    pushed = score(data, "standard", cfg, ee, dt)
    assert pushed[0]["mpkpe_w_mm"] > calm[0]["mpkpe_w_mm"] + 10.0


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
    envs = env_factory(training_physics(), 0)
    bwm = str(tmp_path / "bwm" / "latest.pt")
    rows = evaluate(envs, policy_factory(bwm, 3.0), still_corpus, "standard", EvalCfg(workers=1))
    assert sorted(r["clip"] for r in rows) == ["long", "short"]
    assert all(r["fire_rate"] > 0 for r in rows)  # untrained mixtures: the filter works hard
    inf = float("inf")
    off = evaluate(envs, policy_factory(bwm, inf), still_corpus, "standard", EvalCfg(workers=1))
    assert all(r["fire_rate"] == 0 for r in off)
    mlp = evaluate(
        env_factory(eval_physics(), 0),
        policy_factory(str(tmp_path / "mlp" / "latest.pt"), 3.0),
        still_corpus,
        "fall",
        EvalCfg(workers=2, batch_envs=1),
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
        evaluate(
            env_factory(training_physics(), 0),
            policy_factory("hold", 3.0),
            still_corpus,
            "standard",
            EvalCfg(backend="ray"),
        )
