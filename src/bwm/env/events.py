"""Interval events of paper Table 2, each on its own per-environment countdown.

Pushes every 4-6 s, wrist/torso wrenches every 2-5 s, the block-(iv) mask every 2-5 s; the
countdowns run in control steps.

Where an event may be due, new intervals, kicks, wrenches and visibilities are drawn for all
environments and kept only where it is (`torch.where` on the due mask), and the simulator takes
masked writes. No step asks the device which environments are due, so a GPU step never waits
for the host. `any_due` may skip that work when it knows at no cost that nothing is due (the
MuJoCo C backend reads masks on the host anyway: `Sim.may_write`); by default it never skips.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from bwm.env import randomization as rnd
from bwm.env.config import ObservationCfg, RandomizationCfg
from bwm.sim.protocol import Sim


def _always(mask: torch.Tensor) -> bool:
    return True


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
        any_due: Callable[[torch.Tensor], bool] = _always,
    ) -> None:
        """Draw the first push interval; wrenches are drawn at the first tick.

        `any_due(mask)` is False only when `mask` (n,) bool is known, without a device wait,
        to select nothing (`Sim.may_write`).
        """
        self.n, self.rand, self.obs, self.dt, self.gen = n, rand, obs, dt, gen
        self.device, self.any_due = device, any_due
        self.wrench_bodies = wrench_bodies.to(device)
        self.push_timer = rnd.interval_steps(gen, n, rand.push_interval_s, dt, device)
        self.wrench_timer = torch.zeros(n, dtype=torch.long, device=device)
        self.mask_timer = torch.zeros(n, dtype=torch.long, device=device)
        self.visible = torch.zeros(n, dtype=torch.bool, device=device)

    def _due(self, timer: torch.Tensor, bounds_s: tuple[float, float]) -> torch.Tensor | None:
        """Count down in place; where a timer ran out it gets a new interval.

        Returns the (N,) bool due mask, or None when `any_due` says none is due.
        """
        timer -= 1
        due = timer <= 0
        if not self.any_due(due):
            return None
        fresh = rnd.interval_steps(self.gen, self.n, bounds_s, self.dt, self.device)
        timer.copy_(torch.where(due, fresh, timer))
        return due

    def physics(self, sim: Sim) -> None:
        """Pushes (root velocity kicks) and persistent wrist/torso wrenches that are due."""
        push = self._due(self.push_timer, self.rand.push_interval_s)
        if push is not None:
            lin, ang = rnd.sample_push(self.n, self.rand, self.gen)
            qvel = rnd.pushed_qvel(
                sim.qvel, sim.qpos[:, 3:7], lin.to(self.device), ang.to(self.device)
            )
            sim.set_velocity(push, qvel)
        wrench = self._due(self.wrench_timer, self.rand.wrench_interval_s)
        if wrench is not None:
            force, torque = rnd.sample_wrench(self.n, len(self.wrench_bodies), self.rand, self.gen)
            sim.set_external_wrench(wrench, self.wrench_bodies, force, torque)

    def mask(self) -> None:
        """Redraw block-(iv) visibility where its interval ran out."""
        due = self._due(self.mask_timer, self.obs.mask_interval_s)
        if due is not None:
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
