"""The run configuration: presets on the command line, interface checks, plain-data round trip,
and an environment rebuilt from a checkpoint's stored configuration."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from tests.env import conftest as env_fixtures
from tests.small_model import SMALL

from bwm.cli.train import parse
from bwm.env.config import EnvCfg, FallenCfg, ObservationCfg
from bwm.model.config import ModelCfg, bwm_cpu_small
from bwm.run_config import from_plain
from bwm.train.config import PRESETS, PPOCfg, TrainCfg, interface_sizes
from bwm.train.run import build_runner, cfg_from_checkpoint, make_env

flat_motion, step_clip = env_fixtures.flat_motion, env_fixtures.step_clip


def _flags(obj, prefix: str) -> list[str]:
    """Every tyro flag of a config dataclass instance, nested ones included."""
    out = []
    for f in dataclasses.fields(obj):
        name, value = f"{prefix}.{f.name.replace('_', '-')}", getattr(obj, f.name)
        out += _flags(value, name) if dataclasses.is_dataclass(value) else [name]
    return out


def test_preset_and_override_on_the_command_line():
    cfg = parse(["--preset", "cpu-small", "--env.fallen.fraction", "0.2", "--num-envs", "16"])
    assert cfg.env.fallen.fraction == 0.2 and cfg.num_envs == 16
    assert cfg.model == bwm_cpu_small() and cfg.schedule.enabled
    assert parse(["--preset=paper-gpu"]).num_envs == 4096 and parse([]) == TrainCfg()


def test_paper_gpu_help_shows_every_env_field(capsys):
    with pytest.raises(SystemExit):
        parse(["--preset", "paper-gpu", "--help"])
    text = capsys.readouterr().out
    flags = _flags(EnvCfg(), "--env")
    assert len(flags) > 60
    assert [f for f in flags if f not in text] == []
    assert "(default: 4096)" in text  # the preset's defaults are shown


def test_interface_sizes_are_checked_at_construction():
    assert interface_sizes(EnvCfg(), 29) == {
        "window_dim": 440,
        "state_dim": 67,
        "action_dim": 29,
        "latent_dim": 64,
    }
    with pytest.raises(ValueError, match=r"model\.window_dim is 440 but the env gives 396"):
        TrainCfg(env=EnvCfg(observations=ObservationCfg(window_frames=9)))
    with pytest.raises(ValueError, match=r"model\.latent_dim is 32 but the env gives 64"):
        TrainCfg(model=ModelCfg(latent_dim=32))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_plain_data_round_trip(name):
    cfg = PRESETS[name]()
    plain = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))
    assert from_plain(TrainCfg, plain) == cfg
    with pytest.raises(ValueError, match="no fields"):
        from_plain(TrainCfg, plain | {"nonsense": 1})


def test_env_rebuilt_from_a_checkpoint_observes_the_same(tmp_path, flat_motion, step_clip):
    env_cfg = EnvCfg(
        fallen=FallenCfg(fraction=0.5, bank_size=4),
        observations=dataclasses.replace(ObservationCfg(), window_noise=0.02),
    )
    cfg = TrainCfg(
        env=env_cfg,
        model=SMALL,
        num_envs=4,
        iterations=1,
        seed=7,
        out_dir=tmp_path / "run",
        progress=False,
        ppo=PPOCfg(num_steps_per_env=4, num_epochs=1, num_minibatches=2),
    )
    clips = [flat_motion, step_clip]
    runner = build_runner(cfg, corpus=clips)
    runner.learn()
    runner.env.close()
    stored = cfg_from_checkpoint(tmp_path / "run" / "latest.pt")
    assert stored == cfg

    def first_obs(c: TrainCfg):
        env = make_env(c, clips)
        obs = env.reset()
        out = [obs.window, obs.state, obs.critic, env.step(torch.zeros(4, 29))[0].window]
        env.close()
        return out

    for a, b in zip(first_obs(cfg), first_obs(stored), strict=True):
        assert torch.equal(a, b)
    default = dataclasses.replace(
        cfg, env=dataclasses.replace(env_cfg, observations=ObservationCfg())
    )
    assert not torch.equal(first_obs(default)[0], first_obs(cfg)[0])  # the config matters
