"""Interval events of paper Table 2, each on its own per-environment countdown.

Pushes every 4-6 s, wrist/torso wrenches every 2-5 s, the block-(iv) mask every 2-5 s; the
countdowns run in control steps.

Every call does the same work whatever the countdowns hold: new intervals, kicks, wrenches and
visibilities are drawn for all environments and kept only where an event is due
(`torch.where` on the due mask), and the simulator takes masked writes. No step asks the device
which environments are due, so a GPU step never waits for the host.
"""

from __future__ import annotations

import torch

from bwm.env import randomization as rnd
from bwm.env.config import ObservationCfg, RandomizationCfg
from bwm.sim.protocol import Sim


class Events:
    """Per-environment countdowns and the block-(iv) visibility they redraw."""

    def __init__(
        self,
        n: int,
        rand: RandomizationCfg,
        obs: ObservationCfg,
        dt: float,
        gen: torch.Generator,
        device: torch.device,
        wrench_bodies: torch.Tensor,
    ) -> None:
        """Draw the first push interval; wrenches are drawn at the first tick."""
        self.n, self.rand, self.obs, self.dt, self.gen = n, rand, obs, dt, gen
        self.device = device
        self.wrench_bodies = wrench_bodies.to(device)
        self.push_timer = rnd.interval_steps(gen, n, rand.push_interval_s, dt, device)
        self.wrench_timer = torch.zeros(n, dtype=torch.long, device=device)
        self.mask_timer = torch.zeros(n, dtype=torch.long, device=device)
        self.visible = torch.zeros(n, dtype=torch.bool, device=device)

    def _due(self, timer: torch.Tensor, bounds_s: tuple[float, float]) -> torch.Tensor:
        """Count down in place; where a timer ran out it gets a new interval. Returns (N,) bool."""
        timer -= 1
        due = timer <= 0
        fresh = rnd.interval_steps(self.gen, self.n, bounds_s, self.dt, self.device)
        timer.copy_(torch.where(due, fresh, timer))
        return due

    def physics(self, sim: Sim) -> None:
        """Pushes (root velocity kicks) and persistent wrist/torso wrenches that are due."""
        push = self._due(self.push_timer, self.rand.push_interval_s)
        lin, ang = rnd.sample_push(self.n, self.rand, self.gen)
        qvel = rnd.pushed_qvel(sim.qvel, sim.qpos[:, 3:7], lin.to(self.device), ang.to(self.device))
        sim.set_velocity(push, qvel)
        wrench = self._due(self.wrench_timer, self.rand.wrench_interval_s)
        force, torque = rnd.sample_wrench(self.n, len(self.wrench_bodies), self.rand, self.gen)
        sim.set_external_wrench(wrench, self.wrench_bodies, force, torque)

    def mask(self) -> None:
        """Redraw block-(iv) visibility where its interval ran out."""
        due = self._due(self.mask_timer, self.obs.mask_interval_s)
        self.redraw_mask(due, keep_timer=True)

    def redraw_mask(self, due: torch.Tensor, keep_timer: bool = False) -> None:
        """New visibility (hidden w.p. 2/3) where `due` (N,) bool, a new interval unless kept."""
        prob = self.obs.root_translation_mask_prob
        drawn = rnd.draw_visible(self.n, prob, self.gen, self.device)
        self.visible.copy_(torch.where(due, drawn, self.visible))
        if not keep_timer:
            bounds = self.obs.mask_interval_s
            fresh = rnd.interval_steps(self.gen, self.n, bounds, self.dt, self.device)
            self.mask_timer.copy_(torch.where(due, fresh, self.mask_timer))
