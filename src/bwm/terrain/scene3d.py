"""The annotated scene in 3D for a reviewer: robot (visual meshes), floor and boxes.

`scene_model` compiles the robot with a floor and the terrain's boxes as translucent world
geoms; `contact_frames` picks, per box, the frame where the robot comes closest to it (the
moment it stands, sits or leans on it), so a picture of those frames shows boxes under feet.
Rendering needs an OpenGL context and lives with the CLI (`bwm annotate --plot`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel, build_spec
from bwm.terrain import Terrain
from bwm.terrain.annotate.geometry import geom_segments, robot_box_clearance

BOX_RGBA = (0.2, 0.8, 0.3, 0.55)
"""Colour of annotated boxes (translucent green, the PNG's colour for boxes)."""


def scene_model(rm: RobotModel, terrain: Terrain) -> mujoco.MjModel:
    """The robot with its visual meshes, a floor and the boxes (visual only, no collisions)."""
    spec = build_spec(rm.robot, visual_meshes=True)
    world = spec.worldbody
    floor = world.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], rgba=[0.85, 0.85, 0.85, 1.0]
    )
    floor.contype = floor.conaffinity = 0
    for box in terrain.boxes:
        geom = world.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=box.center,
            quat=box.quat,
            size=box.half_extents,
            rgba=BOX_RGBA,
        )
        geom.contype = geom.conaffinity = 0
    spec.visual.headlight.ambient = [0.5, 0.5, 0.5]
    return spec.compile()


def contact_frames(rm: RobotModel, motion: Motion, terrain: Terrain, count: int) -> list[int]:
    """Up to `count` frames, sorted: per box (most boxes first by order), the closest approach.

    Without boxes, evenly spaced frames.
    """
    if not terrain.boxes:
        return np.linspace(0, motion.num_frames - 1, count).round().astype(int).tolist()
    kin = forward_kinematics(rm, motion)
    a, b, r = geom_segments(rm, kin.geom_xpos, kin.geom_xmat)
    frames = []
    for box in terrain.boxes:
        clear = robot_box_clearance(a, b, r, box.center, box.rotation, box.half_extents)
        frames.append(int(np.argmin(clear.min(axis=1))))
    picked = sorted(set(frames))
    if len(picked) > count:
        picked = [picked[i] for i in np.linspace(0, len(picked) - 1, count).round().astype(int)]
    return picked


def scene_qpos(rm: RobotModel, scene: mujoco.MjModel, motion: Motion, frames: list[int]):
    """Qpos rows of the scene model (same joints as `rm`) at the frames, shape (F, nq)."""
    qpos = rm.qpos(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)[frames]
    if scene.nq != qpos.shape[1]:
        raise ValueError("the scene model's joints differ from the robot's")
    return qpos
