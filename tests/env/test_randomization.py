"""Randomized quantities stay inside their Table 2 ranges over many draws."""

import math

import numpy as np
import torch

from bwm.env import randomization as rnd
from bwm.env.config import ObservationCfg, RandomizationCfg

N = 4000


def _inside(x, bounds):
    lo, hi = bounds
    return bool(torch.all(x >= lo) and torch.all(x <= hi))


def test_startup_draws_inside_ranges():
    cfg, gen = RandomizationCfg(), torch.Generator().manual_seed(0)
    d = rnd.sample_startup(N, 29, cfg, gen)
    assert _inside(d.static_friction, (0.3, 1.6)) and _inside(d.dynamic_friction, (0.3, 1.2))
    assert _inside(d.restitution, (0.0, 0.5)) and _inside(d.mass_scale, (0.8, 2.5))
    assert _inside(d.torso_com_offset_m[:, 0], (-0.025, 0.025))
    assert _inside(d.torso_com_offset_m[:, 1:], (-0.05, 0.05))
    assert _inside(d.joint_default_offset_rad, (-0.01, 0.01))
    # The draws fill their ranges rather than sitting at one value.
    assert d.mass_scale.min() < 0.85 and d.mass_scale.max() > 2.45


def test_events_inside_ranges():
    cfg, gen = RandomizationCfg(), torch.Generator().manual_seed(1)
    lin, ang = rnd.sample_push(N, cfg, gen)
    assert _inside(lin[:, :2], (-0.5, 0.5)) and _inside(lin[:, 2], (-0.2, 0.2))
    assert _inside(ang[:, :2], (-0.52, 0.52)) and _inside(ang[:, 2], (-0.78, 0.78))
    force, torque = rnd.sample_wrench(N, 3, cfg, gen)
    assert _inside(force, (-5.0, 5.0)) and _inside(torque, (-0.3, 0.3))
    steps = rnd.interval_steps(gen, N, cfg.push_interval_s, 0.02)
    assert _inside(steps, (200, 300))
    steps = rnd.interval_steps(gen, N, cfg.wrench_interval_s, 0.02)
    assert _inside(steps, (100, 250))


def test_root_translation_visible_a_third_of_the_time():
    visible = rnd.draw_visible(
        30000, ObservationCfg().root_translation_mask_prob, torch.Generator().manual_seed(2)
    )
    assert abs(visible.float().mean().item() - 1 / 3) < 0.01


def test_restitution_mapping():
    zeta = rnd.restitution_to_dampratio(torch.tensor([0.0, 0.5]))
    assert zeta[0] == 1.0
    # A spring-damper with this damping ratio bounces back at half the impact speed.
    assert math.exp(-zeta[1] * math.pi / math.sqrt(1 - zeta[1] ** 2)) == pytest_approx(0.5)


def pytest_approx(x):
    import pytest

    return pytest.approx(x, rel=1e-5)


def test_startup_written_into_each_env(train_env):
    """Friction, solref, masses and torso CoM in every env's model follow its own draws."""
    sim, d, info = train_env.sim, train_env.startup, train_env.sim.info
    torso, lw, rwr = info.body_ids((train_env.robot.torso_body, *train_env.robot.wrist_bodies))
    for i, m in enumerate(sim.models):
        np.testing.assert_allclose(
            m.geom_friction[info.robot_geom_ids, 0], d.dynamic_friction[i], rtol=1e-6
        )
        # Restitution is only logged by default: the contacts keep their own damping.
        np.testing.assert_array_equal(m.geom_solref[info.robot_geom_ids], info.default_geom_solref)
        scale = m.body_mass[[torso, lw, rwr]] / info.default_body_mass[[torso, lw, rwr]]
        assert np.all((scale >= 0.8 - 1e-6) & (scale <= 2.5 + 1e-6))
        offset = m.body_ipos[torso] - info.default_body_ipos[torso]
        assert abs(offset[0]) <= 0.025 + 1e-7 and np.all(np.abs(offset[1:]) <= 0.05 + 1e-7)
    offsets = train_env.default_joint_pos - torch.tensor(
        train_env.robot.default_joint_pos_rad, dtype=torch.float32
    )
    assert offsets.abs().max() <= 0.01 + 1e-6


def test_restitution_written_as_damping_when_asked(flat_motion):
    """The opt-in mapping puts each env's own damping ratio into its robot geoms."""
    import dataclasses

    from bwm.env.config import EnvCfg, FallenCfg
    from bwm.env.env import TrackingEnv

    base = EnvCfg()
    cfg = dataclasses.replace(
        base,
        randomization=dataclasses.replace(base.randomization, restitution_as_damping=True),
        fallen=FallenCfg(fraction=0.0, bank_size=1),
    )
    env = TrackingEnv(cfg, [flat_motion], 3, sim="mujoco", seed=4)
    try:
        geoms = env.sim.info.robot_geom_ids
        for i, m in enumerate(env.sim.models):
            zeta = rnd.restitution_to_dampratio(env.startup.restitution[i : i + 1]).item()
            np.testing.assert_allclose(m.geom_solref[geoms, 1], zeta, rtol=1e-6)
        assert len({float(m.geom_solref[geoms[0], 1]) for m in env.sim.models}) == 3
    finally:
        env.close()
