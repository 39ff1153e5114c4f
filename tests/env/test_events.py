"""Pushes and wrenches fire at their Table 2 intervals, with kicks inside their ranges."""

import pytest
import torch

from bwm.env.config import ObservationCfg, RandomizationCfg
from bwm.env.events import Events

N, NV = 8, 35


class FakeSim:
    """Records what the events write by mask (as env ids); the state is at rest, upright."""

    def __init__(self):
        self.qpos = torch.zeros(N, 36)
        self.qpos[:, 3] = 1.0
        self.qvel = torch.zeros(N, NV)
        self.pushes, self.wrenches = [], []

    def set_velocity(self, mask, qvel):
        assert mask.dtype == torch.bool and qvel.shape == (N, NV)
        if mask.any():
            self.pushes.append((mask.nonzero().squeeze(-1), qvel[mask]))

    def set_external_wrench(self, mask, bodies, force, torque):
        assert mask.dtype == torch.bool and force.shape == torque.shape == (N, 3, 3)
        if mask.any():
            self.wrenches.append((mask.nonzero().squeeze(-1), force[mask], torque[mask]))


def _fire_steps(records, env):
    return [t for t, ids in records if env in ids.tolist()]


def _host_any(mask):
    return bool(mask.any())


@pytest.mark.parametrize("any_due", [None, _host_any], ids=["masked", "host-gated"])
def test_intervals_and_ranges(any_due):
    """Same intervals whether every tick draws (GPU) or ticks with nothing due skip (MuJoCo C)."""
    sim, gen = FakeSim(), torch.Generator().manual_seed(0)
    ev = Events(
        N,
        RandomizationCfg(),
        ObservationCfg(),
        0.02,
        gen,
        torch.device("cpu"),
        torch.tensor([16, 23, 30]),
        **({} if any_due is None else {"any_due": any_due}),
    )
    push_t, wrench_t = [], []
    for t in range(1000):
        n_p, n_w = len(sim.pushes), len(sim.wrenches)
        ev.physics(sim)
        push_t += [(t, sim.pushes[-1][0])] if len(sim.pushes) > n_p else []
        wrench_t += [(t, sim.wrenches[-1][0])] if len(sim.wrenches) > n_w else []
    for env in range(N):
        gaps = torch.diff(torch.tensor(_fire_steps(push_t, env)))
        assert len(gaps) >= 2 and gaps.min() >= 200 and gaps.max() <= 300  # 4-6 s
        first, *rest = _fire_steps(wrench_t, env)
        gaps = torch.diff(torch.tensor([first, *rest]))
        assert first == 0 and gaps.min() >= 100 and gaps.max() <= 250  # 2-5 s
    kicks = torch.cat([q for _, q in sim.pushes])
    assert kicks[:, :2].abs().max() <= 0.5 and kicks[:, 2].abs().max() <= 0.2
    assert kicks[:, 3:5].abs().max() <= 0.52 and kicks[:, 5].abs().max() <= 0.78
    forces = torch.cat([f for _, f, _ in sim.wrenches])
    torques = torch.cat([tq for _, _, tq in sim.wrenches])
    assert forces.shape[1:] == (3, 3) and forces.abs().max() <= 5.0 and torques.abs().max() <= 0.3


def test_mask_visible_about_a_third():
    gen = torch.Generator().manual_seed(1)
    ev = Events(
        4000,
        RandomizationCfg(),
        ObservationCfg(),
        0.02,
        gen,
        torch.device("cpu"),
        torch.tensor([1]),
    )
    ev.mask()
    assert abs(ev.visible.float().mean().item() - 1 / 3) < 0.03
    assert ev.mask_timer.min() >= 100 and ev.mask_timer.max() <= 250


def test_nothing_due_draws_nothing():
    """With `any_due` False the countdowns only tick: no draw, no write."""
    sim, gen = FakeSim(), torch.Generator().manual_seed(2)
    ev = Events(
        N,
        RandomizationCfg(),
        ObservationCfg(),
        0.02,
        gen,
        torch.device("cpu"),
        torch.tensor([16, 23, 30]),
        any_due=lambda mask: False,
    )
    push, state = ev.push_timer.clone(), gen.get_state()
    ev.physics(sim)
    ev.mask()
    assert torch.equal(ev.push_timer, push - 1) and torch.equal(ev.mask_timer, torch.full((N,), -1))
    assert torch.equal(gen.get_state(), state) and sim.pushes == sim.wrenches == []
