"""Fallen-state initialization (paper 3.5).

At startup a bank of synthetic fallen poses is made: a random trunk tilt about a random
horizontal axis (0 to pi/2: upright to fully prone, supine or on a side) and joints drawn
around the default pose; each is placed by the whole-body collision geometry so its lowest geom
touches the floor and nothing penetrates, settled under gravity with the joints held by PD, then
placed again (settling sinks soft contacts by millimetres) and kept only if no contact,
robot-floor or robot-robot, is deeper than `max_penetration_m`. A curriculum ceiling on the
settled trunk inclination chooses which poses an episode may start from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from bwm.env.config import FallenCfg
from bwm.env.randomization import sample_categorical
from bwm.sim.kinematics import SceneKinematics
from bwm.sim.scene import SceneModel
from bwm.tmath import quat_apply, quat_mul, yaw_quat


def _tilt_quat(rng: np.random.Generator, max_tilt_rad: float) -> np.ndarray:
    """A random yaw followed by a tilt about a random horizontal axis, wxyz (4,)."""
    yaw, axis_angle = rng.uniform(-np.pi, np.pi, size=2)
    tilt = rng.uniform(0.0, max_tilt_rad)
    q_tilt = np.array(
        [
            np.cos(tilt / 2),
            np.cos(axis_angle) * np.sin(tilt / 2),
            np.sin(axis_angle) * np.sin(tilt / 2),
            0.0,
        ]
    )
    q_yaw = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    return quat_mul(torch.as_tensor(q_tilt), torch.as_tensor(q_yaw)).numpy()


def trunk_inclination(torso_quat_w: np.ndarray) -> np.ndarray:
    """Angle between the trunk's z axis and world up, (M, 4) -> (M,) in [0, pi]."""
    q = torch.as_tensor(torso_quat_w, dtype=torch.float64)
    up = torch.zeros(len(q), 3, dtype=torch.float64)
    up[:, 2] = 1.0
    z = quat_apply(q, up)
    return np.arccos(np.clip(z[:, 2].numpy(), -1.0, 1.0))


def random_pose(scene: SceneModel, rng: np.random.Generator, cfg: FallenCfg) -> np.ndarray:
    """Unplaced random fallen qpos (nq,)."""
    robot, lim = scene.robot, scene.joint_range_rad
    width = cfg.joint_noise_fraction * (lim[:, 1] - lim[:, 0])
    joints = np.clip(
        robot.default_joint_pos_rad + rng.uniform(-0.5, 0.5, len(lim)) * width, lim[:, 0], lim[:, 1]
    )
    quat = _tilt_quat(rng, cfg.max_inclination_rad)
    return scene.qpos(np.zeros((1, 3)), quat[None], joints[None])[0]


def bank_seed(seed: int, stream: int) -> int | np.random.SeedSequence:
    """Seed of the bank's generator.

    `seed` itself on stream 0 (training's), else a spawned SeedSequence, statistically
    independent of every stream-0 generator.
    """
    return seed if stream == 0 else np.random.SeedSequence(seed, spawn_key=(stream,))


@dataclass(frozen=True)
class FallenBank:
    """Settled fallen poses at the origin and their trunk inclinations."""

    qpos: torch.Tensor
    """(M, nq), root xy near 0."""
    inclination_rad: torch.Tensor
    """(M,)."""

    @classmethod
    def build(cls, scene: SceneModel, cfg: FallenCfg, seed: int) -> FallenBank:
        """Synthesize, place, settle and filter `cfg.bank_size` poses (a few tries each)."""
        kin, rng = SceneKinematics(scene), np.random.default_rng(bank_seed(seed, cfg.bank_stream))
        torso = int(scene.body_ids((scene.robot.torso_body,))[0])
        poses = []
        for _ in range(4 * cfg.bank_size):
            q = kin.place_on_ground(random_pose(scene, rng, cfg))
            q = kin.place_on_ground(kin.settle(q, cfg.settle_s))
            q[0:2] = 0.0
            if kin.max_penetration_m(q) <= cfg.max_penetration_m:
                poses.append(q)
            if len(poses) == cfg.bank_size:
                break
        if not poses:
            raise RuntimeError("no fallen pose passed the penetration filter")
        qpos = np.stack(poses)
        torso_quat = kin.body_states(qpos, np.zeros((len(qpos), scene.model.nv)))["xquat"][:, torso]
        return cls(
            torch.as_tensor(qpos, dtype=torch.float32),
            torch.as_tensor(trunk_inclination(torso_quat), dtype=torch.float32),
        )

    def to(self, device: torch.device | str) -> FallenBank:
        """The bank on `device`."""
        return FallenBank(self.qpos.to(device), self.inclination_rad.to(device))

    def sample(self, n: int, max_inclination_rad: float, gen: torch.Generator) -> torch.Tensor:
        """N bank rows (n, nq) with settled inclination under the curriculum ceiling.

        When no pose is that upright, the most upright pose is used. Draws on `gen`'s device
        without a host synchronisation.
        """
        ok = self.inclination_rad <= max_inclination_rad
        most_upright = self.inclination_rad == self.inclination_rad.min()
        w = torch.where(ok.any(), ok, most_upright).float()
        return self.qpos[sample_categorical(w, n, gen)]


def place_fallen(qpos: torch.Tensor, xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Bank poses (n, nq) turned by `yaw` (n,) about world z and moved to `xy` (n, 2).

    A pose resting on flat ground stays resting and penetration-free under both.
    """
    out = qpos.clone()
    q_yaw = yaw_quat(yaw)
    out[:, 0:3] = quat_apply(q_yaw, qpos[:, 0:3])
    out[:, 0:2] += xy
    out[:, 3:7] = quat_mul(q_yaw, qpos[:, 3:7])
    return out
