"""`ExpertEnv`: the tracking MDP in which walking in place is not safe, for a privileged expert.

It is `TrackingEnv` with three additions, each switchable in `ExpertEnvCfg`:

- the observation carries `privileged` (N, 12 H): the path features of `bwm.env.expert_obs`
  over the last H steps, newest first (zero before an episode's first step), also appended to
  the critic's input;
- path rewards that keep a gradient at large errors: a wide Gaussian on the horizontal root
  error and on the horizontal root velocity error, and a linear term in the root error;
- an early termination when the horizontal root error exceeds `path_limit_m`, a 0-d tensor the
  trainer's curriculum tightens (`set_path_limit`); it is saved with the environment's state.

The library can hold time-scaled copies of every flat clip (`speed_copies`); `set_max_speed`
restricts sampling to the copies at or below a speed (the trainer's speed curriculum).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from bwm.env.config import EnvCfg
from bwm.env.env import TrackingEnv
from bwm.env.expert_obs import (
    PATH_FEATURES,
    path_errors,
    path_features,
    path_rewards,
    push_history,
)
from bwm.state import Observation, TrackState


@dataclass(frozen=True, kw_only=True)
class ExpertEnvCfg:
    """The expert's additions to the tracking environment."""

    history_steps: int = 3
    """H: steps of path features the expert sees (the current one and H - 1 before it); a short
    history lets it read accelerations and the trend of its error (our choice)."""
    path_pos_weight: float = 1.0
    """Weight of exp(-e^2 / sigma^2) on the horizontal root error, as Table 2's anchor term."""
    path_pos_sigma_m: float = 1.0
    """Its width: Table 2's anchor kernel (0.3 m) is flat beyond ~0.6 m, where a drifted walk
    is; at 1 m the slope is largest near 0.7 m (our choice)."""
    path_vel_weight: float = 1.0
    """Weight of the Gaussian on the horizontal root velocity error: it pays for moving with the
    reference now, before the position error grows (our choice)."""
    path_vel_sigma_m_s: float = 0.5
    """Its width, about half a walking speed (our choice)."""
    path_linear_weight: float = -0.5
    """Weight of the horizontal root error itself (per m): a slope at any distance (our
    choice; at 1 m it costs half of what a perfect path_pos pays)."""
    path_termination: bool = True
    """End an episode when the horizontal root error exceeds the limit (not while a fallen
    start recovers): drifting behind then costs the rest of the episode's reward."""
    path_limit_m: float = 1.0
    """The limit at the start; the trainer's curriculum lowers it (our choice)."""
    speeds: tuple[float, ...] = (0.5, 0.75, 1.0)
    """Playback speeds of the library's copies of every flat clip (`speed_copies`); 1.0 must be
    among them. A slow copy asks for the same steps at a pace the start can follow."""

    def __post_init__(self) -> None:
        if self.history_steps < 1 or self.path_pos_sigma_m <= 0 or self.path_vel_sigma_m_s <= 0:
            raise ValueError(f"bad expert env config: {self}")
        if self.path_limit_m <= 0 or 1.0 not in self.speeds or min(self.speeds) <= 0:
            raise ValueError(f"path_limit_m must be > 0 and speeds positive with 1.0: {self}")

    @property
    def privileged_dim(self) -> int:
        """Width of the `privileged` observation, 12 H."""
        return PATH_FEATURES * self.history_steps


def speed_copies(corpus, joint_names: tuple[str, ...], speeds: tuple[float, ...]):
    """Every flat clip of `corpus` at each speed: (ClipSpecs, speed of each (C,)).

    Clips with terrain are left out (the expert learns the path on flat ground). The copy at
    speed 1 is the clip itself; others come from `bwm.motion.augment.time_scaled`.
    """
    from bwm.env.sampling import ClipSpec
    from bwm.motion.augment import time_scaled
    from bwm.motion.io import read_motion

    specs, speed_of = [], []
    for entry in corpus.clips:
        if entry.terrain:
            continue
        motion = read_motion(corpus.path(entry.motion), joint_names)
        for s in speeds:
            specs.append(ClipSpec(motion if s == 1.0 else time_scaled(motion, s)))
            speed_of.append(s)
    return specs, speed_of


class ExpertEnv(TrackingEnv):
    """`TrackingEnv` plus the privileged path input, path rewards and path termination.

    Args:
        cfg: The tracking environment's configuration.
        expert: The additions (`ExpertEnvCfg`).
        corpus_or_motions: As `TrackingEnv`'s.
        clip_speeds: Playback speed of each library clip (default: all 1).
        **kw: `TrackingEnv`'s other arguments (num_envs, sim, device, seed, robot).
    """

    def __init__(
        self,
        cfg: EnvCfg,
        expert: ExpertEnvCfg,
        corpus_or_motions,
        *,
        clip_speeds: list[float] | None = None,
        **kw,
    ) -> None:
        self.expert = expert
        super().__init__(cfg, corpus_or_motions, **kw)
        dev = self.device
        c = self.lib.num_clips
        self.clip_speed = torch.as_tensor(clip_speeds or [1.0] * c, dtype=torch.float32)
        if self.clip_speed.shape != (c,):
            raise ValueError(f"clip_speeds has {len(self.clip_speed)} entries, the library {c}")
        self._base_weights = self.sampler.weights.clone()
        self.path_hist = torch.zeros(self.num_envs, expert.history_steps, PATH_FEATURES, device=dev)
        self.path_limit_m = torch.tensor(expert.path_limit_m, device=dev)

    # Curriculum hooks --------------------------------------------------------------------
    def set_path_limit(self, limit_m: float) -> None:
        """Root error (m) beyond which a training episode ends."""
        self.path_limit_m = torch.tensor(float(limit_m), device=self.device)

    def set_max_speed(self, speed: float) -> None:
        """Sample only clips played at `speed` or slower (their base weights kept)."""
        keep = (self.clip_speed <= speed + 1e-6).to(self._base_weights)
        self.sampler.set_weights(self._base_weights * keep)

    # Overrides ---------------------------------------------------------------------------
    def robot_state(self) -> TrackState:
        """The robot's state at the last observation (what a teacher labels; no recomputation).

        Valid as long as the simulator is moved only through `step`, `reset` and `set_motion`.
        """
        return self._last_robot

    def reference_state(self) -> TrackState:
        """The reference at the last observation's frame."""
        return self._last_ref

    def load_state_dict(self, state: dict) -> None:
        """Continue from `state_dict`; the last observation's states are read back from it."""
        super().load_state_dict(state)
        self._last_robot = self._robot_state()
        self._last_ref = self.lib.state(self.lib.global_frames(self.clip, self.frame))

    def _reset_envs(self, mask, clips, starts, fallen, place) -> None:
        super()._reset_envs(mask, clips, starts, fallen, place)
        self.path_hist = self.path_hist.masked_fill(mask[:, None, None], 0.0)

    def _reward_and_done(self, robot: TrackState, ref: TrackState, action, robot_b):
        reward, info = super()._reward_and_done(robot, ref, action, robot_b)
        x, root = self.expert, self.idx.root
        pos_err, vel_err = path_errors(
            robot.root_pos_w,
            robot.body_lin_vel_w[:, root],
            ref.root_pos_w,
            ref.body_lin_vel_w[:, root],
        )
        raw = path_rewards(pos_err, vel_err, x.path_pos_sigma_m, x.path_vel_sigma_m_s)
        scale = self._dt if self.cfg.rewards.scale_by_control_dt else 1.0
        weights = {
            "path_pos": x.path_pos_weight,
            "path_vel": x.path_vel_weight,
            "path_pos_linear": x.path_linear_weight,
        }
        weighted = {k: raw[k] * (w * scale) for k, w in weights.items()}
        reward = reward + sum(weighted.values())
        far = (pos_err > self.path_limit_m) & ~self.recovering
        far = far & (x.path_termination and self.cfg.terminations.enabled)
        terminated = info["terminated"] | far
        info = info | {
            "reward_terms": info["reward_terms"] | weighted,
            "reward_raw": info["reward_raw"] | raw,
            "terminations": info["terminations"] | {"path": far},
            "terminated": terminated,
            "done": terminated | info["time_out"],
            "path_error_m": pos_err,
            "path_vel_error_m_s": vel_err,
        }
        return reward, info

    def _observe(self, robot, action=None, ref_now=None, robot_b=None):
        if ref_now is None:
            ref_now = self.lib.state(self.lib.global_frames(self.clip, self.frame))
        self._last_robot, self._last_ref = robot, ref_now
        obs = super()._observe(robot, action, ref_now, robot_b)
        root = self.idx.root
        feat = path_features(
            robot.root_pos_w,
            robot.root_mat_w,
            robot.body_lin_vel_w[:, root],
            robot.body_ang_vel_w[:, root],
            ref_now.root_pos_w,
            ref_now.body_lin_vel_w[:, root],
        )
        self.path_hist = push_history(self.path_hist, feat)
        privileged = self.path_hist.flatten(1)
        out = {f.name: getattr(obs, f.name) for f in dataclasses.fields(Observation)}
        out["critic"] = torch.cat([out["critic"], privileged], -1)
        out["privileged"] = privileged
        return out
