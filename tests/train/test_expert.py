"""The privileged expert: its actor, anchor, curricula, validation carve-out and exact resume."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
import torch

from bwm.checkpoint import save_checkpoint
from bwm.errors import BwmInputError
from bwm.model.config import ModelCfg
from bwm.motion.corpus import save_corpus
from bwm.train.config import PPOCfg
from bwm.train.expert_config import (
    AnchorCfg,
    ExpertCfg,
    PathLimitCfg,
    SpeedCurriculumCfg,
    ValidationCfg,
)
from bwm.train.expert_policy import ExpertActorCritic, bc_error, warm_start
from bwm.train.expert_runner import SpeedCurriculum, selection_key, tightened_limit
from bwm.train.expert_split import VALIDATION_CLIPS, carve_validation
from bwm.train.policies import MLPActorCritic

F, S, A, C, P = 44, 67, 29, 50, 36


def _obs(n: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    return {
        "window": torch.randn(n, 440, generator=g),
        "state": torch.randn(n, S, generator=g),
        "prev_action": torch.randn(n, A, generator=g),
        "privileged": 5 * torch.randn(n, P, generator=g),
        "critic": torch.randn(n, C, generator=g),
    }


def test_bc_error_is_capped_per_sample():
    mean = torch.zeros(3, 2)
    target = torch.tensor([[1.0, 1.0], [3.0, 0.0], [0.0, 0.5]])
    torch.testing.assert_close(bc_error(mean, target, cap=4.0), torch.tensor([2.0, 4.0, 0.25]))


def test_warm_started_expert_acts_as_the_student(tmp_path):
    g = torch.Generator().manual_seed(0)
    m = ModelCfg()
    student = MLPActorCritic(F, S, A, C - P, (32, 16), m)
    with torch.no_grad():
        for p in student.parameters():
            p.copy_(torch.randn(p.shape, generator=g))
    data = _obs(64, g)
    data["window"] = 3 + data["window"]
    student.update_normalizers(data | {"critic": data["critic"][:, : C - P]})
    save_checkpoint(tmp_path / "s.pt", {"policy": student.state_dict(), "train_cfg": None})
    expert = ExpertActorCritic(F, S, A, C, P, (32, 16), m)
    warm_start(expert, tmp_path / "s.pt")
    obs = _obs(8, g)
    expert.priv_normalizer.update(obs["privileged"])
    with torch.no_grad():
        torch.testing.assert_close(expert.action_mean(obs), student.action_mean(obs))
    torch.testing.assert_close(expert.log_std, student.log_std)
    # It does see the privileged input once its columns move.
    with torch.no_grad():
        expert.actor[0].weight[:, -P:] += 0.1
        assert not torch.allclose(expert.action_mean(obs), student.action_mean(obs))


def test_warm_start_refuses_another_network(tmp_path):
    student = MLPActorCritic(F, S, A, C - P, (32,), ModelCfg())
    save_checkpoint(tmp_path / "s.pt", {"policy": student.state_dict(), "train_cfg": None})
    with pytest.raises(BwmInputError, match="does not fit"):
        warm_start(ExpertActorCritic(F, S, A, C, P, (32, 16), ModelCfg()), tmp_path / "s.pt")


def test_anchor_weight_decays_linearly_then_holds():
    cfg = AnchorCfg(weight_start=0.1, weight_end=0.02, decay_iterations=4)
    assert [round(cfg.weight(i), 6) for i in range(6)] == [0.1, 0.08, 0.06, 0.04, 0.02, 0.02]
    assert AnchorCfg(enabled=False).weight(0) == 0.0


def test_path_limit_tightens_only_below_the_trigger():
    cfg = PathLimitCfg(trigger_ratio=0.5, factor=0.8, min_m=0.3)
    assert tightened_limit(1.0, 0.6, cfg) == 1.0
    assert tightened_limit(1.0, 0.4, cfg) == pytest.approx(0.8)
    assert tightened_limit(0.35, 0.1, cfg) == 0.3
    assert tightened_limit(1.0, 0.0, PathLimitCfg(enabled=False)) == 1.0


def test_speed_curriculum_rises_on_survival_and_resumes():
    cfg = SpeedCurriculumCfg(window_iterations=2, survival_rate=0.7, min_episodes=10)
    cur = SpeedCurriculum(cfg, (1.0, 0.5, 0.75))
    assert cur.max_speed == 0.5
    assert not cur.update(6, 6)  # too few episodes
    assert cur.update(6, 3)  # 9 of 12 survived
    assert cur.max_speed == 0.75 and not cur.window
    assert not cur.update(20, 10)
    again = SpeedCurriculum(cfg, (0.5, 0.75, 1.0))
    again.load_state(cur.state())
    assert again.update(20, 20) == cur.update(20, 20) is True
    assert again.max_speed == cur.max_speed == 1.0
    assert not cur.update(100, 100)  # full speed: nothing left
    assert SpeedCurriculum(SpeedCurriculumCfg(enabled=False), (0.5, 1.0)).max_speed == 1.0


def test_selection_prefers_path_success_then_error():
    rows = [
        {"path_sr": 0.33, "path_error_m": 0.2, "mpkpe_mm": 90.0},
        {"path_sr": 0.67, "path_error_m": 0.9, "mpkpe_mm": 120.0},
        {"path_sr": 0.67, "path_error_m": 0.5, "mpkpe_mm": 130.0},
    ]
    assert min(rows, key=selection_key) is rows[2]


def test_validation_clips_are_carved_out(samples):
    fit, val = carve_validation(samples)
    assert {c.name for c in val.clips} == set(VALIDATION_CLIPS)
    assert not {c.name for c in fit.clips} & set(VALIDATION_CLIPS)
    assert len(fit.clips) + len(val.clips) == len(samples.clips)
    with pytest.raises(BwmInputError, match="not in this training split"):
        carve_validation(fit)


def test_expert_cfg_checks():
    with pytest.raises(ValueError, match="mlp"):
        ExpertCfg(train=dataclasses.replace(ExpertCfg().train, policy="bwm"))


@pytest.mark.slow
def test_resume_is_bit_exact(tmp_path, samples):
    """4 iterations straight == 2, stop, resume, 2 more: weights, curve and log identical."""
    from bwm.train.expert_run import run_expert

    fit, val = carve_validation(samples, ("step_rotate_idle_000_002__A026",))
    _, val = carve_validation(samples, ("jog_forward_loop_003__A022",))
    save_corpus(dataclasses.replace(fit, clips=val.clips).absolute(), tmp_path / "v.json")
    train_clip = carve_validation(samples, ("step_rotate_idle_000_002__A026",))[1]
    save_corpus(train_clip.absolute(), tmp_path / "t.json")
    try:
        from bwm.eval.peers import get_peer

        get_peer("holosoma-wbt", 1)
        anchor = True
    except BwmInputError:
        anchor = False
    base = ExpertCfg()
    cfg = ExpertCfg(
        train=dataclasses.replace(
            base.train,
            num_envs=4,
            corpus=tmp_path / "t.json",
            mlp_hidden=(16,),
            critic_warmup_iterations=1,
            ppo=PPOCfg(num_steps_per_env=8, num_epochs=1, num_minibatches=2),
        ),
        path=dataclasses.replace(base.path, speeds=(0.5, 1.0)),
        anchor=AnchorCfg(enabled=anchor),
        speed=SpeedCurriculumCfg(min_episodes=0, survival_rate=0.0),  # rises at once
        validation=ValidationCfg(manifest=tmp_path / "v.json", interval_iterations=2),
    )
    straight = run_expert(cfg.with_out_dir(tmp_path / "a"), iterations=4)
    run_expert(cfg.with_out_dir(tmp_path / "b"), iterations=2)
    resumed = run_expert(cfg, resume=tmp_path / "b" / "model_000002.pt", iterations=4)
    assert resumed.iteration == straight.iteration == 4
    a, b = straight.policy.state_dict(), resumed.policy.state_dict()
    for (name, p), q in zip(a.items(), b.values(), strict=True):
        assert torch.equal(p, q), name

    def strip(rows):
        return [{k: v for k, v in r.items() if not k.startswith(("perf/", "wall"))} for r in rows]

    assert strip(resumed.curve) == strip(straight.curve)
    assert [r["iteration"] for r in straight.curve] == [0, 2, 4]
    for r, q in zip(strip(resumed.history), strip(straight.history), strict=True):
        assert r == q, {k: (r[k], q.get(k)) for k in r if r[k] != q.get(k)}
    logged = [json.loads(x) for x in (tmp_path / "b" / "log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in logged] == [1, 2, 3, 4]
    assert resumed.speed.max_speed == 1.0  # the curriculum rose and came back with the resume
    assert math.isfinite(straight.curve[-1]["path_error_m"])


def test_load_expert_round_trip(tmp_path):
    from bwm.train.expert_run import build_expert, load_expert

    xcfg = ExpertCfg(train=dataclasses.replace(ExpertCfg().train, mlp_hidden=(16,)))
    expert = build_expert(xcfg, 50)
    with torch.no_grad():
        expert.actor[0].weight.add_(1.0)
    save_checkpoint(tmp_path / "x.pt", {"policy": expert.state_dict(), "expert_cfg": xcfg})
    loaded, cfg = load_expert(tmp_path / "x.pt")
    assert cfg == xcfg
    for (k, v), w in zip(expert.state_dict().items(), loaded.state_dict().values(), strict=True):
        assert torch.equal(v, w), k


@pytest.mark.slow
def test_timed_checkpoint_keeps_only_the_newest(tmp_path, samples):
    from bwm.train.expert_run import run_expert

    clip = carve_validation(samples, ("step_rotate_idle_000_002__A026",))[1]
    save_corpus(clip.absolute(), tmp_path / "t.json")
    base = ExpertCfg()
    cfg = ExpertCfg(
        train=dataclasses.replace(
            base.train,
            num_envs=2,
            corpus=tmp_path / "t.json",
            mlp_hidden=(8,),
            iterations=3,
            ppo=PPOCfg(num_steps_per_env=4, num_epochs=1, num_minibatches=2),
        ),
        path=dataclasses.replace(base.path, speeds=(1.0,)),
        anchor=AnchorCfg(enabled=False),
        checkpoint_minutes=1e-9,  # every iteration is past due
    ).with_out_dir(tmp_path / "run")
    runner = run_expert(cfg)
    assert sorted(p.name for p in (tmp_path / "run").glob("*.pt")) == [
        "latest.pt",
        "model_000003.pt",
    ]
    assert runner.iteration == 3
