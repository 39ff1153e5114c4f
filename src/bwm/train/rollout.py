"""Rollout storage and collection: T steps of N environments, plus each segment's prefix."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from bwm.train.policies import OBS_KEYS


@dataclass
class Segment:
    """One rollout segment: every array is (N, T, ...) with environments first."""

    data: dict[str, Tensor]
    """Observations, actions, log-probs, rewards, dones, next states and windows; `value` once
    `value_segment` has run."""
    prefix: Any
    """The policy's detached recurrent state before the segment (a KV cache, or None)."""
    last_critic_obs: Tensor
    """The critic's observation after the segment, (N, D)."""
    infos: list[dict] = field(default_factory=list)
    """The environment's per-step info mappings (for logging)."""

    def select(self, env_ids: Tensor) -> tuple[dict[str, Tensor], Any]:
        """The minibatch of environments `env_ids`: (B, T, ...) arrays and their prefix."""
        data = {k: v[env_ids] for k, v in self.data.items()}
        prefix = None if self.prefix is None else self.prefix.select(env_ids)
        return data, prefix


def as_obs_dict(obs) -> dict[str, Tensor]:
    """The environment's observation as a dict (it may be a mapping or a dataclass)."""
    if isinstance(obs, dict):
        return obs
    return {f.name: getattr(obs, f.name) for f in dataclasses.fields(obs)}


def _obs(obs: dict[str, Tensor]) -> dict[str, Tensor]:
    out = {k: obs[k] for k in OBS_KEYS if k in obs}
    out.setdefault("window_clean", obs["window"])
    return out


def episode_sums(values: Tensor, done: Tensor, running: Tensor) -> tuple[Tensor, Tensor]:
    """Sums of `values` over each episode that ends in a segment, carried across segments.

    rsl_rl's "mean reward" is this sum of the reward over finished episodes.

    Args:
        values: Per-step values, (N, T).
        done: The episode ends after the step, bool (N, T).
        running: Each environment's sum so far in its current episode, (N,).

    Returns:
        (finished, running): the sums of the episodes that ended, (K,) in step order, and the
        running sums after the segment, (N,).
    """
    finished = []
    for t in range(values.shape[1]):
        running = running + values[:, t]
        finished.append(running[done[:, t]])
        running = torch.where(done[:, t], torch.zeros_like(running), running)
    return torch.cat(finished), running


def episode_totals(values: Tensor, done: Tensor, running: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """`episode_sums` reduced on the device: the finished episodes' total, count, running sums.

    The total of the finished episodes' sums and their count are 0-d, the running sums after
    the segment (N,); the mean is `total / count`. No boolean indexing: nothing waits for the
    device.
    """
    total = values.new_zeros(())
    for t in range(values.shape[1]):
        running = running + values[:, t]
        total = total + torch.where(done[:, t], running, 0.0).sum()
        running = torch.where(done[:, t], torch.zeros_like(running), running)
    return total, done.sum(), running


def collect(
    env,
    policy,
    obs: dict[str, Tensor],
    steps: int,
    generator: torch.Generator,
    threads: tuple[int, int] | None = None,
) -> tuple[Segment, dict[str, Tensor]]:
    """Step `env` for `steps` control steps with `policy`; return the segment and the last obs.

    `threads` = (policy, environment) torch threads on the CPU: the policy's matmuls gain from
    a second thread, the environment's small tensor ops lose from it.
    """
    prefix = policy.prefix()
    rows: list[dict[str, Tensor]] = []
    infos = []
    for _ in range(steps):
        if threads is not None:
            torch.set_num_threads(threads[0])
        act = policy.act(obs, generator)
        if threads is not None:
            torch.set_num_threads(threads[1])
        next_obs, reward, done, info = env.step(act.action)
        next_obs = as_obs_dict(next_obs)
        row = _obs(obs)
        row.update(
            action=act.action,
            log_prob=act.log_prob,
            mean=act.mean,
            log_std=act.log_std,
            reward=reward,
            done=done,
            fired=act.fired,
            next_state=next_obs["state"],
            next_window=next_obs["window"],
        )
        row.update(act.extras or {})
        if "time_out" in info:
            row["time_out"] = info["time_out"]
        rows.append(row)
        infos.append(info)
        obs = next_obs
    data = {k: torch.stack([r[k] for r in rows], dim=1) for k in rows[0]}
    return Segment(data, prefix, obs["critic"], infos), obs


@torch.no_grad()
def value_segment(critic, seg: Segment) -> Tensor:
    """V of every step, stored as `seg.data["value"]` (N, T); returns V after the segment (N,).

    The critic does not steer the rollout, so it values the segment once, batched over all T
    steps, before the update (at 64 envs, 0.8 ms per step of the rollout's loop otherwise).
    """
    seg.data["value"] = critic(seg.data["critic"])
    return critic(seg.last_critic_obs)
