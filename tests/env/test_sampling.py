"""Terrain ratio, frozen sampling, boxes rebuilt only at resample."""

import numpy as np
import torch

from bwm.env.config import SamplingCfg
from bwm.env.sampling import MotionSampler, clip_weights


def test_terrain_ratio_and_categories():
    labels = ["flat"] * 6 + ["stairs", "stairs", "seat", "platform"]
    w = clip_weights(labels, SamplingCfg())
    assert np.isclose(w[:6].sum(), 0.8) and np.isclose(w[6:].sum(), 0.2)
    assert np.isclose(w[6:8].sum(), w[8])  # categories share equally, clips within them
    cfg = SamplingCfg(terrain_ratio=0.5, category_weights=(("stairs", 3.0), ("seat", 1.0)))
    w = clip_weights(labels, cfg)
    assert np.isclose(w[6:8].sum(), 0.375) and np.isclose(w[8], 0.125) and w[9] == 0
    assert np.isclose(clip_weights(["flat", "flat"], SamplingCfg()).sum(), 1.0)


def test_sampler_frequencies(eval_env):
    sampler = MotionSampler(eval_env.lib, SamplingCfg(), torch.Generator().manual_seed(0))
    clips, starts = sampler.sample(20000)
    assert abs((clips == 1).float().mean().item() - 0.2) < 0.015
    assert torch.all(starts < eval_env.lib.clip_len[clips])


def test_boxes_follow_the_clip_and_change_only_at_resample(eval_env):
    sim, lib = eval_env.sim, eval_env.lib
    box_geom = sim.scene.box_geom_ids[0]
    eval_env.set_motion(torch.tensor([0, 1]), torch.tensor([1, 0]), torch.tensor([0, 0]))
    assert np.allclose(sim.models[0].geom_size[box_geom], lib.box_half[1, 0].numpy())
    assert np.allclose(sim.datas[0].mocap_pos[0], lib.box_centers[1, 0].numpy())
    assert sim.datas[1].mocap_pos[0, 2] < -5  # a flat clip parks every slot
    for _ in range(3):
        eval_env.step(torch.zeros(4, 29))
    assert np.allclose(sim.models[0].geom_size[box_geom], lib.box_half[1, 0].numpy())
    assert eval_env.clip[:2].tolist() == [1, 0]
