"""Fallen starts: placed on the ground by the collision geometry, never in penetration."""

import numpy as np
import torch

from bwm.env.fallen import place_fallen
from bwm.sim.kinematics import SceneKinematics


def test_bank_poses_touch_ground_without_penetration(train_env):
    bank = train_env.fallen_bank
    kin = SceneKinematics(train_env.scene)
    for q in bank.qpos.double().numpy():
        assert abs(kin.lowest_point_z(q)) < 1e-5
        assert kin.max_penetration_m(q) <= train_env.cfg.fallen.max_penetration_m
    assert torch.all(bank.inclination_rad >= 0) and torch.all(bank.inclination_rad <= np.pi)


def test_placing_turns_and_moves_without_sinking(train_env, rng):
    bank, kin = train_env.fallen_bank, SceneKinematics(train_env.scene)
    n = len(bank.qpos)
    xy = torch.as_tensor(rng.uniform(-3, 3, (n, 2)), dtype=torch.float32)
    yaw = torch.as_tensor(rng.uniform(-3, 3, n), dtype=torch.float32)
    placed = place_fallen(bank.qpos, xy, yaw)
    for q in placed.double().numpy():
        assert abs(kin.lowest_point_z(q)) < 1e-5


def test_curriculum_ceiling(train_env):
    bank, gen = train_env.fallen_bank, torch.Generator().manual_seed(0)
    ceiling = float(bank.inclination_rad.median())
    rows = bank.sample(200, ceiling, gen)
    incl = {
        tuple(q.tolist()): float(i) for q, i in zip(bank.qpos, bank.inclination_rad, strict=True)
    }
    assert max(incl[tuple(q.tolist())] for q in rows) <= ceiling
    # Below every pose: the most upright one is used.
    rows = bank.sample(5, -1.0, gen)
    assert torch.all(rows == bank.qpos[bank.inclination_rad.argmin()])


def test_env_fallen_start_is_not_terminated_while_recovering(eval_env):
    ids = torch.tensor([0, 1])
    eval_env.set_motion(ids, torch.tensor([0, 0]), torch.tensor([0, 20]), fallen=True)
    kin = SceneKinematics(eval_env.scene)
    for q in eval_env.sim.qpos[:2].double().numpy():
        assert abs(kin.lowest_point_z(q)) < 1e-5  # resting on the floor, not on the reference
    _, _, _, info = eval_env.step(torch.zeros(4, 29))
    assert torch.all(info["fallen_start"][:2]) and torch.all(info["recovering"][:2])
    assert torch.all(info["recovery_gate"][:2] < 1.0)
    for v in info["terminations"].values():
        assert not v[:2].any()
