"""A cheap environment with the tracking environment's interface, for testing the trainer.

The policy must output, on its first `TASK_DIMS` action entries, the target hidden in the
window's first entries; episodes have random lengths. Everything is seeded and its state
can be saved for resume tests.
"""

from __future__ import annotations

import torch

WINDOW, STATE, ACTION, CRITIC = 440, 67, 29, 40
TASK_DIMS = 3


class ToyEnv:
    def __init__(self, num_envs: int, seed: int = 0, nan_at_step: int | None = None) -> None:
        self.n = num_envs
        self.gen = torch.Generator().manual_seed(seed)
        self.nan_at_step = nan_at_step
        self.steps = 0
        self.target = torch.zeros(num_envs, ACTION)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self.horizon = torch.zeros(num_envs, dtype=torch.long)
        self.joint = torch.zeros(num_envs, ACTION)
        self.prev_action = torch.zeros(num_envs, ACTION)
        self.start = torch.ones(num_envs, dtype=torch.bool)

    def _new_episodes(self, mask: torch.Tensor) -> None:
        k = int(mask.sum())
        self.target[mask] = 0.5 * torch.randn(k, ACTION, generator=self.gen)
        self.horizon[mask] = torch.randint(10, 40, (k,), generator=self.gen)
        self.t[mask] = 0
        self.joint[mask] = 0.0
        self.prev_action[mask] = 0.0
        self.start = mask.clone()

    def _obs(self) -> dict[str, torch.Tensor]:
        clean = torch.zeros(self.n, WINDOW)
        clean[:, :ACTION] = self.target
        noise = 0.05 * (2 * torch.rand(self.n, WINDOW, generator=self.gen) - 1)
        state = torch.zeros(self.n, STATE)
        state[:, :ACTION] = self.joint
        critic = torch.cat([self.target, self.joint[:, : CRITIC - ACTION]], dim=1)
        return {
            "window": clean + noise,
            "window_clean": clean,
            "state": state,
            "prev_action": self.prev_action.clone(),
            "critic": critic,
            "episode_start": self.start.clone(),
        }

    def reset(self) -> dict[str, torch.Tensor]:
        self._new_episodes(torch.ones(self.n, dtype=torch.bool))
        return self._obs()

    def step(self, action: torch.Tensor):
        err = (action - self.target)[:, :TASK_DIMS].square().mean(-1)
        reward = torch.exp(-err / 0.1)
        if self.nan_at_step is not None and self.steps == self.nan_at_step:
            reward = reward.clone()
            reward[0] = float("nan")
        self.steps += 1
        self.joint = action.clamp(-3, 3)
        self.prev_action = action.clone()
        self.t += 1
        done = self.t >= self.horizon
        info = {"reward/track": reward, "time_out": done.clone(), "episode/length": self.t.float()}
        self.start = torch.zeros_like(done)
        if done.any():
            self._new_episodes(done)
        return self._obs(), reward, done, info

    def state_dict(self) -> dict:
        return {
            k: (v.clone() if torch.is_tensor(v) else v)
            for k, v in vars(self).items()
            if k not in ("gen",)
        } | {"gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            if k == "gen":
                self.gen.set_state(v)
            else:
                setattr(self, k, v.clone() if torch.is_tensor(v) else v)
