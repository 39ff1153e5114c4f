import torch

from bwm.env.config import TerminationCfg
from bwm.env.terminations import deviation_terms, time_out
from bwm.state import BodyIndex, TrackState
from bwm.tmath import quat_from_rotvec, quat_to_mat


def _state(g1, dz=0.0, tilt=0.0, ee_dz=0.0):
    n, b = 1, len(g1.tracked_bodies)
    pos = torch.zeros(n, b, 3)
    pos[..., 2] = 0.8 + dz
    idx = BodyIndex.of(g1)
    pos[:, idx.end_effectors, 2] += ee_dz
    quat = quat_from_rotvec(torch.tensor([tilt, 0.0, 0.0])).repeat(n, b, 1)
    z = torch.zeros(n, b, 3)
    return TrackState(
        pos, quat, quat_to_mat(quat), z, z, torch.zeros(n, 29), torch.zeros(n, 29), idx.root
    ), idx


def _fired(g1, recovering=False, **kw):
    ref, idx = _state(g1)
    robot, _ = _state(g1, **kw)
    out = deviation_terms(robot, ref, idx, TerminationCfg(), torch.tensor([recovering]))
    return {k for k, v in out.items() if v.item()}


def test_thresholds(g1):
    assert _fired(g1, dz=-0.2) == set()
    assert _fired(g1, dz=-0.3) == {"anchor_height", "end_effector_height"}
    assert _fired(g1, ee_dz=0.3) == {"end_effector_height"}
    # 1 - cos(tilt) > 0.8 needs a tilt above acos(0.2) = 1.37 rad.
    assert _fired(g1, tilt=1.3) == set()
    assert _fired(g1, tilt=1.45) == {"anchor_tilt"}


def test_not_while_recovering(g1):
    assert _fired(g1, recovering=True, dz=-0.5, tilt=1.5) == set()


def test_time_out():
    frame, last = torch.tensor([3, 9, 2]), torch.tensor([9, 9, 9])
    assert time_out(frame, last, torch.tensor([3, 3, 50]), None).tolist() == [False, True, False]
    assert time_out(frame, last, torch.tensor([3, 3, 50]), 50).tolist() == [False, True, True]
