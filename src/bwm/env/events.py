"""Interval events of paper Table 2, each on its own per-environment countdown.

Pushes every 4-6 s, wrist/torso wrenches every 2-5 s, the block-(iv) mask every 2-5 s; the
countdowns run in control steps.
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
        self.rand, self.obs, self.dt, self.gen, self.device = rand, obs, dt, gen, device
        self.wrench_bodies = wrench_bodies
        self.push_timer = rnd.interval_steps(gen, n, rand.push_interval_s, dt, device)
        self.wrench_timer = torch.zeros(n, dtype=torch.long, device=device)
        self.mask_timer = torch.zeros(n, dtype=torch.long, device=device)
        self.visible = torch.zeros(n, dtype=torch.bool, device=device)

    def _due(self, timer: torch.Tensor, bounds_s: tuple[float, float]) -> torch.Tensor:
        """Count down; envs whose timer ran out get a new interval and are returned."""
        timer -= 1
        ids = (timer <= 0).nonzero().squeeze(-1)
        if ids.numel():
            timer[ids] = rnd.interval_steps(self.gen, len(ids), bounds_s, self.dt, self.device)
        return ids

    def physics(self, sim: Sim) -> None:
        """Pushes (root velocity kicks) and persistent wrist/torso wrenches that are due."""
        push = self._due(self.push_timer, self.rand.push_interval_s)
        if push.numel():
            lin, ang = rnd.sample_push(len(push), self.rand, self.gen)
            qpos, qvel = sim.qpos[push], sim.qvel[push]
            qvel = rnd.pushed_qvel(qvel, qpos[:, 3:7], lin.to(self.device), ang.to(self.device))
            sim.set_state(push, qpos, qvel)
        wrench = self._due(self.wrench_timer, self.rand.wrench_interval_s)
        if wrench.numel():
            nb = len(self.wrench_bodies)
            force, torque = rnd.sample_wrench(len(wrench), nb, self.rand, self.gen)
            sim.set_external_wrench(wrench, self.wrench_bodies, force, torque)

    def mask(self) -> None:
        """Redraw block-(iv) visibility where its interval ran out."""
        ids = self._due(self.mask_timer, self.obs.mask_interval_s)
        if ids.numel():
            self.redraw_mask(ids, keep_timer=True)

    def redraw_mask(self, ids: torch.Tensor, keep_timer: bool = False) -> None:
        """New visibility (hidden w.p. 2/3) for envs `ids`, and a new interval unless kept."""
        prob = self.obs.root_translation_mask_prob
        self.visible[ids] = rnd.draw_visible(len(ids), prob, self.gen, self.device)
        if not keep_timer:
            self.mask_timer[ids] = rnd.interval_steps(
                self.gen, len(ids), self.obs.mask_interval_s, self.dt, self.device
            )
