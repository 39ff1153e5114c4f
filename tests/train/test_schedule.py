"""The 3.5 schedule on a toy run: flat phase, the switch to terrain and fallen starts, and the
fallen-inclination curriculum the runner drives."""

from __future__ import annotations

import dataclasses
import math

import pytest
from tests.env import conftest as env_fixtures
from tests.small_model import SMALL

from bwm.env.config import EnvCfg, FallenCfg, TerminationCfg
from bwm.train.config import FallenCurriculumCfg, PPOCfg, ScheduleCfg, TrainCfg
from bwm.train.run import build_runner
from bwm.train.schedule import FallenCurriculum, should_switch

flat_motion, step_clip = env_fixtures.flat_motion, env_fixtures.step_clip


def test_curriculum_rises_on_recoveries_and_stops_at_the_ceiling():
    cfg = FallenCurriculumCfg(
        start_rad=0.5, step_rad=0.4, window_iterations=2, recovery_rate=0.8, min_episodes=5
    )
    cur = FallenCurriculum(cfg, max_rad=1.2)
    assert not cur.update(3, 3)  # too few episodes in the window
    assert cur.update(3, 2) and cur.ceiling_rad == pytest.approx(0.9)  # 5 of 6 recovered
    assert not cur.update(10, 7) and cur.rate() == pytest.approx(0.7)  # window restarted
    assert not cur.update(10, 6)  # 13 of 20
    assert cur.update(10, 10)  # the last two: 16 of 20
    assert cur.ceiling_rad == pytest.approx(1.2) and not cur.update(10, 10)  # 0.9 + 0.4, capped
    off = FallenCurriculum(dataclasses.replace(cfg, enabled=False), max_rad=1.2)
    assert off.ceiling_rad == 1.2 and not off.update(10, 10)


def test_switch_at_the_iteration_or_by_the_tracking_reward():
    cfg = ScheduleCfg(enabled=True, switch_iteration=10, switch_tracking_reward=0.5)
    assert not should_switch(cfg, 1, 3, {"reward/tracking": 0.4})
    assert should_switch(cfg, 1, 3, {"reward/tracking": 0.6})
    assert should_switch(cfg, 1, 10, {})
    assert not should_switch(cfg, 2, 10, {}) and not should_switch(ScheduleCfg(), 1, 99, {})


def test_toy_run_switches_phase_and_the_runner_drives_the_curriculum(
    tmp_path, flat_motion, step_clip
):
    env = EnvCfg(
        fallen=FallenCfg(fraction=1.0, bank_size=4),
        terminations=TerminationCfg(max_episode_s=0.1),  # 5-step episodes
    )
    cfg = TrainCfg(
        env=env,
        model=SMALL,
        num_envs=6,
        iterations=4,
        seed=1,
        out_dir=tmp_path / "run",
        save_interval=100,
        progress=False,
        ppo=PPOCfg(num_steps_per_env=10, num_epochs=1, num_minibatches=2),
        schedule=ScheduleCfg(enabled=True, phase2_num_envs=4, switch_iteration=2),
        curriculum=FallenCurriculumCfg(start_rad=0.3, step_rad=0.5, min_episodes=1),
    )
    runner = build_runner(cfg, corpus=[flat_motion, step_clip])
    assert runner.env.fallen_max_inclination_rad == pytest.approx(0.3)
    history = runner.learn()
    phases = [h["schedule/phase"] for h in history]
    assert phases == [1, 2, 2, 2] and runner.env.num_envs == 4
    # Phase 1: flat clips only, no fallen starts; phase 2: both.
    assert runner.env.cfg.sampling.terrain_ratio == 0.2 and runner.env.cfg.fallen.fraction == 1.0
    assert history[0]["fallen/episodes"] == 0 and history[-1]["fallen/episodes"] > 0
    assert all(h["episode/length"] <= 5 for h in history)
    # The runner hands each promotion to the env; the ceiling never falls, only phase 2 moves it.
    ceilings = [h["fallen/max_inclination_rad"] for h in history]
    assert ceilings[0] == pytest.approx(0.3) and ceilings == sorted(ceilings)
    assert runner.env.fallen_max_inclination_rad == pytest.approx(ceilings[-1])
    before = runner.curriculum.ceiling_rad
    runner.advance_schedule({"fallen/episodes": 10, "fallen/recovered": 9})
    expected = min(before + 0.5, math.pi / 2)
    assert runner.env.fallen_max_inclination_rad == pytest.approx(expected)
    runner.advance_schedule({"fallen/episodes": 10, "fallen/recovered": 0})
    assert runner.curriculum.ceiling_rad == pytest.approx(expected)
    runner.env.close()


def test_resume_in_phase_two_continues_there(tmp_path, flat_motion, step_clip):
    cfg = TrainCfg(
        env=EnvCfg(fallen=FallenCfg(fraction=0.5, bank_size=4)),
        model=SMALL,
        num_envs=4,
        iterations=2,
        seed=2,
        out_dir=tmp_path / "a",
        save_interval=1,
        progress=False,
        ppo=PPOCfg(num_steps_per_env=4, num_epochs=1, num_minibatches=2),
        schedule=ScheduleCfg(enabled=True, phase2_num_envs=2, switch_iteration=1),
    )
    first = build_runner(cfg, corpus=[flat_motion, step_clip])
    first.learn()
    first.env.close()
    again = dataclasses.replace(cfg, iterations=3, resume=tmp_path / "a" / "model_000002.pt")
    resumed = build_runner(again, corpus=[flat_motion, step_clip])
    assert resumed.phase == 2 and resumed.env.num_envs == 2 and resumed.iteration == 2
    resumed.learn()
    assert resumed.history[-1]["schedule/phase"] == 2
    resumed.env.close()
