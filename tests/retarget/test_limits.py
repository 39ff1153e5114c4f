"""Limits, objective and foot lock of the retargeter against independent references."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest
from mink.limits.collision_avoidance_limit import compute_contact_normal_jacobian
from scipy.spatial.transform import Rotation

from bwm.retarget.config import ContactConfig, default_config
from bwm.retarget.contact import FootLock
from bwm.retarget.ik import Retargeter
from bwm.retarget.tasks import rotation_vector


@pytest.fixture(scope="module")
def retargeter(g1):
    return Retargeter(g1, default_config(), human_height_m=1.32, fps=50.0)


def _random_poses(rt, rng, n: int):
    """Joints spread over (a little past) their ranges, the root tilted: arms meet legs."""
    lo, hi = rt.model.jnt_range[1:].T
    adr = rt.rm.joint_qpos_adr
    for _ in range(n):
        q = rt.q_default.copy()
        q[adr] = rng.uniform(lo - 0.05, hi + 0.05)
        q[:3] = rng.normal(scale=0.2, size=3) + np.array([0.0, 0.0, 0.8])
        q[3:7] = Rotation.random(random_state=rng).as_quat(scalar_first=True)
        rt.conf.update(q)
        yield rt.conf.data


def test_floor_rows_are_the_sole_sites_vertical_jacobian_rows(retargeter, rng):
    floor = retargeter.limits[-2]
    n, nv = floor.num_rows, retargeter.model.nv
    G, h, jac = np.empty((n, nv)), np.empty(n), np.empty((3, nv))
    for data in _random_poses(retargeter, rng, 20):
        assert floor.fill(data, G, h) == n
        for r, sid in enumerate(floor.site_ids):
            mujoco.mj_jacSite(retargeter.model, data, jac, None, int(sid))
            np.testing.assert_allclose(G[r], -jac[2], rtol=0, atol=1e-12)
        z = data.site_xpos[floor.site_ids, 2]
        np.testing.assert_allclose(h, floor.gain * (z - floor.margin_m), atol=1e-15)


def test_collision_rows_are_every_pair_within_the_detection_distance(retargeter, rng):
    """Brute force over all pairs: the broadphase never drops a pair that gets a row."""
    col = retargeter.limits[-1]
    model, nv, distmax = retargeter.model, retargeter.model.nv, col.collision_detection_distance
    G, h = np.empty((col.num_rows, nv)), np.empty(col.num_rows)
    fromto, normal, jac1, jac2 = np.empty(6), np.empty(3), np.empty((3, nv)), np.empty((3, nv))
    rows_seen = 0
    for data in _random_poses(retargeter, rng, 300):
        k = col.fill(data, G, h)
        expected_G, expected_h = [], []
        for g1, g2 in col.geom_id_pairs:
            dist = mujoco.mj_geomDistance(model, data, g1, g2, distmax, fromto)
            if dist >= distmax:
                continue
            row = compute_contact_normal_jacobian(model, data, g1, g2, fromto, normal, jac1, jac2)
            expected_G.append(-row if dist >= 0 else row)
            gap = max(dist - col.minimum_distance_from_collisions, -col.MAX_PUSH_M)
            expected_h.append(col.gain * gap)
        assert k == len(expected_G)
        if k:
            np.testing.assert_allclose(G[:k], expected_G, rtol=0, atol=1e-12)
            np.testing.assert_allclose(h[:k], expected_h, rtol=0, atol=1e-15)
        rows_seen += k
    assert rows_seen > 100  # the poses did bring geoms together


def test_rotation_vector_is_scipys_rotvec(rng):
    rot = Rotation.random(200, random_state=rng)
    mats = rot.as_matrix()
    ours = rotation_vector(mats)
    np.testing.assert_allclose(ours, rot.as_rotvec(), atol=1e-9)
    # Small angles (the IK's usual errors) and the identity.
    small = Rotation.from_rotvec(rng.normal(scale=1e-4, size=(50, 3)))
    np.testing.assert_allclose(rotation_vector(small.as_matrix()), small.as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(rotation_vector(np.eye(3)[None]), 0.0, atol=0.0)
    # Angles close to pi, where the axis comes from a small skew part.
    axes = Rotation.random(50, random_state=rng).as_rotvec()
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    near_pi = Rotation.from_rotvec(axes * (np.pi - 1e-3))
    np.testing.assert_allclose(rotation_vector(near_pi.as_matrix()), near_pi.as_rotvec(), atol=1e-9)


def test_constant_tasks_are_summed_once_into_the_same_objective(retargeter, rng):
    """H and c of the in-place QP equal mink's stacked least squares, posture task included."""
    rt, qp = retargeter, retargeter.qp
    for data in _random_poses(rt, rng, 5):
        assert data is rt.conf.data
        H, c = qp._objective()
        jac = np.vstack([t.cost[:, None] * t.compute_jacobian(rt.conf) for t in rt.tasks])
        err = np.concatenate([-t.cost * t.gain * t.compute_error(rt.conf) for t in rt.tasks])
        H_ref = jac.T @ jac + qp.damping * np.eye(rt.model.nv)
        np.testing.assert_allclose(H, H_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c, -(err @ jac), rtol=1e-12, atol=1e-12)
    assert any(isinstance(t, mink.PostureTask) and t.gain > 0 for t in rt.tasks)


def test_foot_lock_touches_when_low_and_slow_and_releases_on_speed_or_lift():
    cfg = ContactConfig()
    feet, dt = FootLock(cfg), 0.02
    still = np.array([[0.0, 0.1, 0.08], [0.0, -0.1, 0.08]])
    assert feet.update(still, still, dt).tolist() == [True, True]  # low (its lowest) and slow
    assert feet.update(still, still, dt).tolist() == [False, False]  # already locked
    assert feet.locked.tolist() == [True, True]
    step = still.copy()
    step[0, 0] += 0.9 * cfg.release_speed_m_s * dt  # between touch and release speed: held
    step[1, 2] += 1.2 * cfg.height_above_lowest_m  # above touch height, below release: held
    feet.update(step, step, dt)
    assert feet.locked.tolist() == [True, True]
    fast = step.copy()
    fast[0, 0] += 1.1 * cfg.release_speed_m_s * dt  # faster than the release speed
    fast[1, 2] = still[1, 2] + 1.6 * cfg.height_above_lowest_m  # heel lifted
    assert feet.update(fast, fast, dt).tolist() == [False, False]
    assert feet.locked.tolist() == [False, False]
    back = fast.copy()
    back[0, 0] += 1.1 * cfg.release_speed_m_s * dt  # the left foot still moving fast
    back[1, 2] = still[1, 2]  # the right heel down again, still (in x, y)
    assert feet.update(back, back, dt).tolist() == [False, True]
