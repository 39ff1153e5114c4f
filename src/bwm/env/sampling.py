"""The motion library on device tensors and the sampler that assigns clips to environments.

Every clip's reference kinematics are computed once, on the same scene the simulator runs and
by the same MuJoCo calls the backends use to refresh their state, so a robot initialised on the
reference reproduces the reference's body poses and velocities exactly. A clip's terrain boxes
are padded to the K slots with parked boxes. Sampling weights are fixed when the sampler is
built (frozen for the epoch); an environment's clip, and with it its boxes, changes only when
its episode is reset, so reference and geometry never disagree (paper 3.3).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from bwm.env.config import SamplingCfg
from bwm.env.randomization import sample_categorical
from bwm.env.rewards import in_root_frame
from bwm.motion.motion import Motion
from bwm.observations import window_static_blocks
from bwm.sim.kinematics import SceneKinematics
from bwm.sim.reference import box_slot_arrays, reference_qvel
from bwm.sim.scene import SceneModel
from bwm.state import TrackState
from bwm.terrain.box import Terrain
from bwm.tmath import body_velocity_w

FLAT = "flat"


@dataclass(frozen=True)
class ClipSpec:
    """One clip for the library: its motion, its terrain (None on flat ground), its label."""

    motion: Motion
    terrain: Terrain | None = None
    label: str = FLAT


def clips_from(corpus_or_motions, joint_names: tuple[str, ...]) -> list[ClipSpec]:
    """ClipSpecs from a `bwm.motion.corpus.Corpus`, or a sequence of Motions / ClipSpecs.

    A corpus clip whose terrain is not a bwm box JSON (a mesh, say) cannot be built from box
    slots; it is left out with a warning rather than played on the wrong ground.
    """
    from bwm.motion.corpus import Corpus

    if isinstance(corpus_or_motions, Corpus):
        from bwm.motion.io import read_motion
        from bwm.terrain.box import load_terrain

        c, out, skipped = corpus_or_motions, [], []
        for e in c.clips:
            if e.terrain and not e.terrain.endswith(".json"):
                skipped.append(e.name)
                continue
            terrain = load_terrain(c.path(e.terrain)) if e.terrain else None
            label = e.label or (FLAT if terrain is None else "other")
            out.append(ClipSpec(read_motion(c.path(e.motion), joint_names), terrain, label))
        if skipped:
            warnings.warn(
                f"clips with non-box terrain left out of the motion library: {skipped}",
                stacklevel=2,
            )
        return out
    return [x if isinstance(x, ClipSpec) else ClipSpec(x) for x in corpus_or_motions]


class MotionLibrary:
    """All clips' reference states, concatenated frame-wise on `device`."""

    def __init__(self, clips: Sequence[ClipSpec], scene: SceneModel, device: torch.device) -> None:
        """Compute every clip's kinematics and terrain arrays.

        Raises:
            ValueError: With no clips, or a clip whose frame rate is not the control rate.
        """
        if not clips:
            raise ValueError("the motion library needs at least one clip")
        control_hz = 1.0 / scene.cfg.control_dt_s
        kin = SceneKinematics(scene)
        tracked = scene.body_ids(scene.robot.tracked_bodies)
        qpos, qvel, lens, boxes = [], [], [], []
        for c in clips:
            if abs(c.motion.fps - control_hz) > 1e-6:
                raise ValueError(
                    f"clip {c.motion.name!r} is at {c.motion.fps} Hz, not {control_hz}"
                )
            m = c.motion
            qpos.append(scene.qpos(m.root_pos_w, m.root_quat_w, m.joint_pos))
            qvel.append(reference_qvel(m, scene))
            lens.append(m.num_frames)
            boxes.append(box_slot_arrays(c.terrain, scene.cfg.num_box_slots, m.name))
        qpos_all, qvel_all = np.concatenate(qpos), np.concatenate(qvel)
        s = kin.body_states(qpos_all, qvel_all)
        f32 = {"dtype": torch.float32, "device": device}
        xpos = torch.as_tensor(s["xpos"], **f32)
        lin, ang = body_velocity_w(
            xpos,
            torch.as_tensor(s["cvel"], **f32),
            torch.as_tensor(s["subtree_com"], **f32)[
                :, scene.root_body_id : scene.root_body_id + 1
            ],
        )
        t = torch.as_tensor(tracked, device=device)
        self.body_pos_w, self.body_quat_w = xpos[:, t], torch.as_tensor(s["xquat"], **f32)[:, t]
        mats = torch.as_tensor(s["xmat"], **f32).reshape(len(xpos), -1, 3, 3)
        self.body_mat_w = mats[:, t]
        self.body_lin_vel_w, self.body_ang_vel_w = lin[:, t], ang[:, t]
        self.qpos, self.qvel = torch.as_tensor(qpos_all, **f32), torch.as_tensor(qvel_all, **f32)
        self.joint_pos = self.qpos[:, scene.joint_qpos_adr]
        self.joint_vel = self.qvel[:, scene.joint_dof_adr]
        self.root_index = scene.robot.tracked_bodies.index(scene.robot.root_body)
        self.control_dt_s = scene.cfg.control_dt_s
        self.clip_len = torch.tensor(lens, device=device)
        self.clip_start = torch.cumsum(self.clip_len, 0) - self.clip_len
        self.labels = tuple(c.label for c in clips)
        self.names = tuple(c.motion.name for c in clips)
        self.is_terrain = torch.tensor([c.terrain is not None for c in clips], device=device)
        self._precompute()
        self.box_centers, self.box_quats, self.box_half = (
            torch.as_tensor(np.stack([b[i] for b in boxes]), dtype=torch.float32, device=device)
            for i in range(3)
        )

    def _precompute(self) -> None:
        """Reference-only quantities per frame: root-frame bodies and static window blocks."""
        every = torch.arange(len(self.qpos), device=self.clip_len.device)
        s = self.state(every)
        self.body_pos_b, self.body_mat_b = in_root_frame(s)
        clip = torch.repeat_interleave(
            torch.arange(self.num_clips, device=every.device), self.clip_len
        )
        prev = torch.maximum(every - 1, self.clip_start[clip])
        root = self.root_index
        self.window_static = window_static_blocks(
            self.joint_pos,
            self.body_pos_w[:, root],
            self.body_mat_w[:, root],
            self.body_pos_w[prev, root],
            self.body_mat_w[prev, root],
        )

    @property
    def num_clips(self) -> int:
        """Number of clips C."""
        return len(self.labels)

    def state(self, frames: torch.Tensor) -> TrackState:
        """Reference state at global frame indices (N,)."""
        return TrackState(
            self.body_pos_w[frames],
            self.body_quat_w[frames],
            self.body_mat_w[frames],
            self.body_lin_vel_w[frames],
            self.body_ang_vel_w[frames],
            self.joint_pos[frames],
            self.joint_vel[frames],
            self.root_index,
            (self.body_pos_b[frames], self.body_mat_b[frames])
            if hasattr(self, "body_pos_b")
            else None,
        )

    def global_frames(self, clip_ids: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Global frame indices of local frames (...), clamped into each clip (N, ...)."""
        last = self.clip_len[clip_ids] - 1
        while last.dim() < local.dim():
            last = last[..., None]
        start = self.clip_start[clip_ids].reshape(last.shape)
        return start + torch.minimum(local.clamp_min(0), last)


def clip_weights(labels: Sequence[str], cfg: SamplingCfg) -> np.ndarray:
    """Sampling probability per clip: flat clips share 1 - ratio, terrain categories the ratio.

    Inside the terrain share, categories are weighted by `cfg.category_weights` and clips
    uniformly within a category. With only flat or only terrain clips, that kind gets it all.
    """
    lab: np.ndarray = np.asarray(labels)
    flat: np.ndarray = lab == FLAT
    cat_w = dict(cfg.category_weights)
    terrain_cats = [c for c in dict.fromkeys(lab[~flat]) if cat_w.get(c, 0.0) > 0]
    w = np.zeros(len(lab))
    if flat.any():
        w[flat] = 1.0 / flat.sum()
    if terrain_cats:
        total = sum(cat_w[c] for c in terrain_cats)
        for c in terrain_cats:
            sel = lab == c
            w[sel] = cat_w[c] / total / sel.sum()
    ratio = cfg.terrain_ratio if flat.any() and terrain_cats else float(not flat.any())
    w[flat] *= 1.0 - ratio
    w[~flat] *= ratio
    return w / w.sum()


class MotionSampler:
    """Draws (clip, start frame) pairs with weights frozen at construction."""

    def __init__(self, lib: MotionLibrary, cfg: SamplingCfg, generator: torch.Generator) -> None:
        """Freeze the clip weights of `lib` under `cfg`."""
        self.lib, self.cfg, self.gen = lib, cfg, generator
        self.weights = torch.as_tensor(
            clip_weights(lib.labels, cfg), dtype=torch.float32, device=lib.clip_len.device
        )
        self._min_remaining = round(cfg.min_remaining_s / lib.control_dt_s)

    def set_weights(self, weights: torch.Tensor) -> None:
        """New clip weights (C,), for the next epoch only: call between epochs, never inside."""
        if weights.shape != self.weights.shape or (weights < 0).any() or weights.sum() <= 0:
            raise ValueError(f"need {tuple(self.weights.shape)} non-negative weights, not all 0")
        self.weights = (weights / weights.sum()).to(self.weights)

    def sample(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Clip ids (n,) and local start frames (n,) on the library's device."""
        clips = sample_categorical(self.weights, n, self.gen)
        if not self.cfg.random_start:
            return clips, torch.zeros_like(clips)
        span = (self.lib.clip_len[clips] - self._min_remaining).clamp_min(1)
        u = torch.rand(n, generator=self.gen, device=self.gen.device).to(span.device)
        return clips, (u * span).long()
