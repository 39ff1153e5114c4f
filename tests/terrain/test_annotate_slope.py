"""The real crawl-up-a-slope clip against its ramp mesh (needs the sample clips)."""

from __future__ import annotations

import numpy as np
import pytest

from bwm.motion.io import read_motion
from bwm.terrain.annotate import AnnotateCfg, annotate
from bwm.terrain.mesh import box_vs_mesh, read_obj, surface_below

pytestmark = pytest.mark.samples

TOP_TOL_M, ANGLE_TOL_DEG = 0.03, 10.0
"""The issue's bounds: box top within 3 cm of the mesh, normal within 10 degrees."""


@pytest.fixture(scope="module")
def crawl(samples, g1_model):
    entry = samples.clip("motion_crawl_slope")
    motion = read_motion(samples.path(entry.motion), g1_model.robot.joint_names)
    mesh = read_obj(samples.path(entry.terrain))
    result = annotate(g1_model, motion, AnnotateCfg())
    errors = np.array([box_vs_mesh(b, mesh) for b in result.terrain.boxes])
    level = np.array(
        [surface_below(mesh, b.top_center[:2])[1][2] > 0.999 for b in result.terrain.boxes]
    )
    return result, errors, level


def test_mesh_reads_as_a_ramp_to_a_41cm_platform(samples):
    mesh = read_obj(samples.path(samples.clip("motion_crawl_slope").terrain))
    top, normal = surface_below(mesh, np.array([0.0, 1.5]))
    mid, ramp = surface_below(mesh, np.array([0.0, 0.0]))
    assert abs(top - 0.41157303) < 1e-6 and normal[2] == pytest.approx(1.0)
    assert 0.0 < mid < top and np.degrees(np.arccos(ramp[2])) == pytest.approx(12.6, abs=1.0)


def test_platform_is_recovered_on_the_mesh(crawl):
    result, errors, level = crawl
    on_platform = level & (np.abs(errors[:, 0]) < TOP_TOL_M) & (errors[:, 1] < ANGLE_TOL_DEG)
    assert on_platform.any()
    assert result.label in ("platform", "stairs", "other")


def test_a_box_lies_on_the_ramp(crawl):
    _, errors, level = crawl
    ramp = ~level & (np.abs(errors[:, 0]) < TOP_TOL_M) & (errors[:, 1] < ANGLE_TOL_DEG)
    assert ramp.any()


def test_every_box_lies_on_the_mesh(crawl):
    _, errors, _ = crawl
    assert np.all(np.abs(errors[:, 0]) < TOP_TOL_M) and np.all(errors[:, 1] < ANGLE_TOL_DEG)
