"""One interface for every policy that can drive the G1 in bwm's tracking environment.

A peer acts for a batch of B environments. It is given bwm's observation (window c_t, state
s_t, a_{t-1}, episode start) and the robot's and the reference's kinematic state, and returns
an action in bwm's action space: the PD target is q* = default + bwm_scale * a. A peer trained
with its own action scale s converts, a_bwm = s * clip(a_peer, -100, 100) / bwm_scale. Each
peer keeps its own clock and memory per environment; `reset(mask)` (or `episode_start` in the
observation) starts them again.

The state types are the shared contracts of `bwm.state`, which the environment fills
(`TrackingEnv.robot_state()`, `reference_state()` and the observation `step` returns).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from bwm.state import Observation, TrackState

ACTION_CLIP = 100.0
"""Raw actions are clipped to +-100 before scaling (holosoma's convention, also bwm's peers)."""


class PeerPolicy(Protocol):
    """A policy behind the peer interface."""

    name: str
    """Row label in reports."""

    def reset(self, mask: Tensor) -> None:
        """Temporal reset of the environments in `mask` (B,) bool (episode start)."""
        ...

    def act(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """The action (B, 29) in bwm's action space for the current step.

        `ref` is the reference at the frame the robot is at (the environment's
        `reference_state()`); a peer that needs older frames remembers them.
        """
        ...


def to_bwm_action(a_peer: Tensor, peer_scale: Tensor, bwm_scale: Tensor) -> Tensor:
    """a_bwm = s * clip(a_peer, -100, 100) / bwm_scale: the same PD target, (B, J)."""
    return peer_scale * a_peer.clamp(-ACTION_CLIP, ACTION_CLIP) / bwm_scale


def from_bwm_action(a_bwm: Tensor, peer_scale: Tensor, bwm_scale: Tensor) -> Tensor:
    """The peer's raw action for a bwm action (inverse of `to_bwm_action` inside the clip)."""
    return (a_bwm * bwm_scale / peer_scale).clamp(-ACTION_CLIP, ACTION_CLIP)


class HoldPeer:
    """PD on the default pose: action 0 at every step, the "does nothing" row of every table.

    No balance: on flat ground the robot tips over and falls within about 1 s in the
    evaluation physics (0.70-0.90 s on four sample clips), so its score says what falling
    scores, not what standing still scores (that is the `stand` peer).
    """

    def __init__(self, num_envs: int, name: str = "hold") -> None:
        """A hold policy for `num_envs` environments."""
        self.name, self.num_envs = name, num_envs

    def reset(self, mask: Tensor) -> None:
        """Nothing to forget."""

    def act(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """Zeros (B, 29): q* = default."""
        return torch.zeros_like(obs.prev_action)


def joint_permutation(names: list[str] | tuple[str, ...], ours: tuple[str, ...]) -> np.ndarray:
    """Index p with theirs[p] == ours (their columns reordered into ours), by name.

    Raises:
        ValueError: When the two sets of joint names differ.
    """
    if sorted(names) != sorted(ours):
        raise ValueError(f"joint names differ: {sorted(set(names) ^ set(ours))}")
    return np.array([list(names).index(n) for n in ours])
