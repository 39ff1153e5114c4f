"""The batched tracking environment of paper 3.1-3.5 over one `bwm.sim.Sim`.

Public API:
    `TrackingEnv(cfg, corpus_or_motions, num_envs, sim="mujoco"|"warp", device, seed)` with
    `reset() -> Observation`, `step(action) -> (Observation, reward, done, info)`,
    `set_motion(env_ids, clip_ids, start_frames, fallen=False)`, `set_fallen_curriculum(rad)`,
    `robot_state()`, `reference_state()`, `close()`;
    `Observation` (window (N, 440), state (N, 67), prev_action (N, 29), critic (N, 1542),
    episode_start (N,)); `EnvCfg` and `eval_cfg()`; `ClipSpec`; the sizes `WINDOW_DIM`,
    `STATE_DIM` and `policy_input_dim()`.
"""

from __future__ import annotations

from bwm.env.config import EnvCfg, ObservationCfg, eval_cfg
from bwm.env.env import TrackingEnv
from bwm.env.sampling import ClipSpec
from bwm.observations import FRAME_DIM, STATE_DIM, policy_input_dim
from bwm.state import Observation, TrackState

WINDOW_DIM = ObservationCfg().window_frames * FRAME_DIM
"""Reference window c_t with the default 10 frames: 10 x 44 = 440 (paper 3.2)."""

__all__ = [
    "STATE_DIM",
    "WINDOW_DIM",
    "ClipSpec",
    "EnvCfg",
    "Observation",
    "TrackState",
    "TrackingEnv",
    "eval_cfg",
    "policy_input_dim",
]
