"""The 3D review scene: robot, floor and boxes in one model; frames where boxes are used."""

from __future__ import annotations

import numpy as np

from bwm.motion.kinematics import forward_kinematics
from bwm.synth import make_clip
from bwm.terrain import Terrain
from bwm.terrain.annotate.geometry import geom_segments, robot_box_clearance
from bwm.terrain.scene3d import contact_frames, scene_model, scene_qpos


def test_scene_holds_the_robot_a_floor_and_every_box(g1_model):
    clip = make_clip("stairs", 0)
    model = scene_model(g1_model, clip.terrain)
    assert model.nq == g1_model.model.nq
    boxes = model.geom_type == 6  # mjGEOM_BOX
    np.testing.assert_allclose(
        model.geom_size[boxes], [b.half_extents for b in clip.terrain.boxes], atol=1e-9
    )
    assert scene_qpos(g1_model, model, clip.motion, [0, 5]).shape == (2, model.nq)


def test_contact_frames_are_each_boxs_closest_approach(g1_model):
    clip = make_clip("step", 0)
    frames = contact_frames(g1_model, clip.motion, clip.terrain, 4)
    kin = forward_kinematics(g1_model, clip.motion)
    a, b, r = geom_segments(g1_model, kin.geom_xpos, kin.geom_xmat)
    box = clip.terrain.boxes[0]
    clear = robot_box_clearance(a, b, r, box.center, box.rotation, box.half_extents).min(axis=1)
    assert frames == [int(np.argmin(clear))]
    last = clip.motion.num_frames - 1
    assert contact_frames(g1_model, clip.motion, Terrain(()), 3) == [0, round(last / 2), last]
