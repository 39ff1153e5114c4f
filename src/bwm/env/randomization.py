"""Domain randomization of paper Table 2: samplers (pure) and the writes into the simulator.

Startup quantities are drawn once per environment when the environment is built; pushes,
wrist/torso wrenches and the root-translation mask are redrawn at their intervals. Every draw is
made by the generator it is given, on that generator's device (a CUDA generator draws on the
GPU: nothing is copied from the host per step).
MuJoCo has one Coulomb coefficient per contact, so of the two Table 2 friction draws the
dynamic one is what the robot geoms get (the static draw is kept for logging); robot geoms
have contact priority, so their coefficient is the contact's. MuJoCo has no restitution
coefficient either: on request (`restitution_as_damping`) a restitution e becomes the contact's
damping ratio, the one whose spring-damper bounce returns e of the impact speed,
zeta = -ln e / sqrt(pi^2 + ln^2 e); by default it is only logged, since a soft contact that
damped also bounces feet at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from bwm.env.config import RandomizationCfg
from bwm.sim.protocol import SceneInfo, Sim
from bwm.tmath import quat_apply_inv, quat_from_rotvec, quat_mul


def uniform(
    gen: torch.Generator,
    shape: tuple[int, ...],
    bounds: tuple[float, float],
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """Uniform draws in [low, high) of `shape`, made on `gen`'s device, then on `device`."""
    lo, hi = bounds
    u = torch.rand(shape, generator=gen, device=gen.device)
    return (lo + (hi - lo) * u).to(device)


def sample_categorical(weights: torch.Tensor, n: int, gen: torch.Generator) -> torch.Tensor:
    """N indices (n,) drawn with probabilities proportional to `weights` (C,), by inverse CDF.

    Zero-weight entries are never drawn. Unlike `torch.multinomial` it checks nothing on the
    device, so it never makes the host wait for a GPU.
    """
    cdf = torch.cumsum(weights, 0)
    u = torch.rand(n, generator=gen, device=gen.device).to(weights.device)
    idx = torch.searchsorted(cdf, u * cdf[-1:], right=True)
    return idx.clamp_max(len(weights) - 1)


def interval_steps(
    gen: torch.Generator,
    n: int,
    bounds_s: tuple[float, float],
    dt: float,
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """Countdowns (n,) in control steps, uniform in the interval `bounds_s` seconds."""
    return (uniform(gen, (n,), bounds_s, device) / dt).round().long().clamp_min(1)


def draw_visible(
    n: int, mask_prob: float, gen: torch.Generator, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """Block-(iv) visibility (n,) bool: hidden with probability `mask_prob` (Table 2: 2/3)."""
    return uniform(gen, (n,), (0.0, 1.0), device) >= mask_prob


def restitution_to_dampratio(e: torch.Tensor) -> torch.Tensor:
    """Damping ratio of a linear spring-damper whose bounce has restitution e (...)."""
    log_e = torch.log(e.clamp_min(1e-12))
    zeta = -log_e / torch.sqrt(math.pi**2 + log_e**2)
    # No bounce at all is critical damping.
    return torch.where(e > 0, zeta, torch.ones_like(zeta)).clamp(max=1.0)


@dataclass(frozen=True)
class StartupDraws:
    """Per-environment startup randomization (paper Table 2)."""

    static_friction: torch.Tensor
    """(N,)."""
    dynamic_friction: torch.Tensor
    """(N,), the coefficient the robot geoms get."""
    restitution: torch.Tensor
    """(N,)."""
    mass_scale: torch.Tensor
    """(N, 3) for the torso and the two wrists."""
    torso_com_offset_m: torch.Tensor
    """(N, 3)."""
    joint_default_offset_rad: torch.Tensor
    """(N, J)."""

    def cpu(self) -> StartupDraws:
        """The same draws as CPU tensors."""
        return StartupDraws(**{k: v.cpu() for k, v in vars(self).items()})


def sample_startup(
    n: int, num_joints: int, cfg: RandomizationCfg, gen: torch.Generator
) -> StartupDraws:
    """Draw every startup quantity for n environments (CPU tensors: written once, at build)."""
    com = torch.cat(
        [uniform(gen, (n, 1), cfg.torso_com_x_m), uniform(gen, (n, 2), cfg.torso_com_yz_m)], -1
    )
    return StartupDraws(
        static_friction=uniform(gen, (n,), cfg.static_friction),
        dynamic_friction=uniform(gen, (n,), cfg.dynamic_friction),
        restitution=uniform(gen, (n,), cfg.restitution),
        mass_scale=uniform(gen, (n, 3), cfg.wrist_torso_mass_scale),
        torso_com_offset_m=com,
        joint_default_offset_rad=uniform(gen, (n, num_joints), cfg.joint_default_offset_rad),
    ).cpu()


def apply_startup(
    sim: Sim,
    draws: StartupDraws,
    torso_id: int,
    wrist_ids: tuple[int, ...],
    restitution_as_damping: bool = False,
) -> None:
    """Write friction, wrist/torso mass, torso CoM (and restitution if asked) into every env."""
    info: SceneInfo = sim.info
    n, g = sim.num_envs, len(info.robot_geom_ids)
    envs = torch.arange(n)
    geoms = torch.as_tensor(info.robot_geom_ids)
    friction = torch.as_tensor(info.default_geom_friction, dtype=torch.float32).repeat(n, 1, 1)
    friction[:, :, 0] = draws.dynamic_friction[:, None]
    sim.set_model_field(envs, "geom_friction", geoms, friction)
    if restitution_as_damping:
        solref = torch.as_tensor(info.default_geom_solref, dtype=torch.float32).repeat(n, 1, 1)
        solref[:, :, 1] = restitution_to_dampratio(draws.restitution)[:, None].expand(n, g)
        sim.set_model_field(envs, "geom_solref", geoms, solref)
    bodies = torch.tensor([torso_id, *wrist_ids])
    mass = torch.as_tensor(info.default_body_mass[bodies.numpy()], dtype=torch.float32)
    inertia = torch.as_tensor(info.default_body_inertia[bodies.numpy()], dtype=torch.float32)
    sim.set_model_field(envs, "body_mass", bodies, mass * draws.mass_scale)
    # Inertia scales with mass (same shape, denser link).
    sim.set_model_field(envs, "body_inertia", bodies, inertia * draws.mass_scale[..., None])
    ipos = torch.as_tensor(info.default_body_ipos[[torso_id]], dtype=torch.float32)
    sim.set_model_field(envs, "body_ipos", bodies[:1], ipos + draws.torso_com_offset_m[:, None])
    sim.recompute_constants()


def sample_push(
    n: int, cfg: RandomizationCfg, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Root velocity kicks: linear (n, 3) and angular (n, 3), world frame (paper Table 2).

    On `gen`'s device.
    """
    lin = torch.cat(
        [uniform(gen, (n, 2), cfg.push_lin_xy_m_s), uniform(gen, (n, 1), cfg.push_lin_z_m_s)], -1
    )
    ang = torch.cat(
        [uniform(gen, (n, 2), cfg.push_ang_rp_rad_s), uniform(gen, (n, 1), cfg.push_ang_yaw_rad_s)],
        -1,
    )
    return lin, ang


def pushed_qvel(
    qvel: torch.Tensor, root_quat_w: torch.Tensor, lin_w: torch.Tensor, ang_w: torch.Tensor
) -> torch.Tensor:
    """Free-joint velocities (n, nv) after adding a world-frame kick (n, 3), (n, 3).

    MuJoCo's free joint takes linear velocity in the world and angular velocity in the body.
    """
    out = qvel.clone()
    out[:, 0:3] += lin_w
    out[:, 3:6] += quat_apply_inv(root_quat_w, ang_w)
    return out


def sample_wrench(
    n: int, num_bodies: int, cfg: RandomizationCfg, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Persistent forces (n, B, 3) and torques (n, B, 3) on the wrists and torso, on `gen`."""
    return (
        uniform(gen, (n, num_bodies, 3), cfg.force_n),
        uniform(gen, (n, num_bodies, 3), cfg.torque_nm),
    )


def reset_noise(
    qpos: torch.Tensor,
    joint_adr: torch.Tensor,
    limits: torch.Tensor,
    cfg: RandomizationCfg,
    gen: torch.Generator,
) -> torch.Tensor:
    """Reference-state init with mjlab's pose noise: root xy/z, roll/pitch/yaw, joints.

    Args:
        qpos: Reference states (B, nq), modified in place and returned.
        joint_adr: Qpos address per joint, (J,).
        limits: Hard joint ranges (J, 2) the noisy joints are clamped into.
        cfg: Noise ranges.
        gen: Generator.
    """
    n, dev = len(qpos), qpos.device
    qpos[:, 0:2] += uniform(gen, (n, 2), cfg.reset_pos_xy_m, dev)
    qpos[:, 2] += uniform(gen, (n,), cfg.reset_pos_z_m, dev)
    rotvec = torch.cat(
        [uniform(gen, (n, 2), cfg.reset_rp_rad, dev), uniform(gen, (n, 1), cfg.reset_yaw_rad, dev)],
        -1,
    )
    qpos[:, 3:7] = quat_mul(quat_from_rotvec(rotvec), qpos[:, 3:7])
    joints = qpos[:, joint_adr] + uniform(gen, (n, len(joint_adr)), cfg.reset_joint_rad, dev)
    qpos[:, joint_adr] = torch.clamp(joints, limits[:, 0], limits[:, 1])
    return qpos
