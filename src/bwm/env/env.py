"""`TrackingEnv`: the batched tracking MDP of paper 3.1-3.5, a thin stateful shell.

It holds per-environment counters and histories and calls the pure functions of
`observations`, `rewards`, `terminations`, `randomization`, `sampling` and `fallen`; the physics
is a `bwm.sim.Sim` (MuJoCo C or MuJoCo Warp). One `step` is one 50 Hz control period.

A training step never waits for the device: every draw is made on a generator on the env's
device, and events and resets are computed for all environments and applied where due
(`torch.where` on masks, masked simulator writes), so no step asks which environments are due.
The work is skipped only where the simulator knows at no cost that nothing is due
(`Sim.may_write`: MuJoCo C, whose physics reads every mask on the host anyway).
"""

from __future__ import annotations

import torch

from bwm.env import randomization as rnd
from bwm.env import rewards as rw
from bwm.env.config import EnvCfg
from bwm.env.events import Events
from bwm.env.fallen import FallenBank, place_fallen
from bwm.env.resume import env_state, load_env_state
from bwm.env.sampling import MotionLibrary, MotionSampler, clips_from
from bwm.env.terminations import deviation_terms, time_out
from bwm.observations import (
    STATE_DIM,
    critic_observation,
    noisy_masked_window,
    proprioception,
    reference_window_from_static,
)
from bwm.robots import Robot, get_robot
from bwm.sim import make_sim
from bwm.sim.scene import SceneModel
from bwm.state import BodyIndex, Observation, TrackState
from bwm.tmath import body_velocity_w, quat_to_mat


class TrackingEnv:
    """N tracking environments over one simulator backend.

    Args:
        cfg: The whole configuration (`bwm.env.config.eval_cfg` for evaluation).
        corpus_or_motions: A `Corpus`, or Motions / `ClipSpec`s (Motions are flat ground).
        num_envs: Batch size N.
        sim: "mujoco" or "warp".
        device: Torch device of every tensor.
        seed: Seeds sampling, randomization and the fallen-pose bank.
        robot: A `Robot` or registry name.
    """

    def __init__(
        self,
        cfg: EnvCfg,
        corpus_or_motions,
        num_envs: int,
        sim: str = "mujoco",
        device: str = "cpu",
        seed: int = 0,
        robot: Robot | str = "g1",
    ) -> None:
        self.cfg, self.num_envs, self.device = cfg, num_envs, torch.device(device)
        self.robot = get_robot(robot) if isinstance(robot, str) else robot
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        self._seed = seed
        self.scene = SceneModel.build(self.robot, cfg.scene)
        self.sim = make_sim(
            self.robot,
            num_envs,
            backend=sim,
            device=device,
            num_threads=cfg.num_threads,
            scene=self.scene,
        )
        self.scene_info = self.sim.info
        self.lib = MotionLibrary(
            clips_from(corpus_or_motions, self.robot.joint_names), self.scene, self.device
        )
        self.sampler = MotionSampler(self.lib, cfg.sampling, self.gen)
        self._init_indices()
        self._init_buffers()
        self._init_randomization()
        self._bank: FallenBank | None = None
        self.fallen_max_inclination_rad = cfg.fallen.max_inclination_rad

    # Construction -------------------------------------------------------------------------
    def _init_indices(self) -> None:
        r, info, dev = self.robot, self.scene_info, self.device
        self.idx = BodyIndex.of(r, dev)
        self._tracked = torch.as_tensor(info.body_ids(r.tracked_bodies), device=dev)
        self._root_body = info.root_body_id
        self._jq = torch.as_tensor(info.joint_qpos_adr, device=dev)
        self._jd = torch.as_tensor(info.joint_dof_adr, device=dev)
        self._limits = rw.soft_limits(
            torch.as_tensor(info.joint_range_rad, dtype=torch.float32, device=dev),
            self.cfg.rewards.soft_joint_limit_factor,
        )
        self._hard_limits = torch.as_tensor(info.joint_range_rad, dtype=torch.float32, device=dev)
        self._ankles = torch.tensor(
            [i for i, n in enumerate(r.joint_names) if "ankle" in n], device=dev
        )
        self._imu_mat_b = quat_to_mat(
            torch.as_tensor(info.root_imu_quat_b, dtype=torch.float32, device=dev)
        )
        self._scale = torch.tensor(r.action_scale, dtype=torch.float32, device=dev)
        self._wrench_bodies = torch.as_tensor(info.body_ids((r.torso_body, *r.wrist_bodies)))
        self._window_offsets = torch.arange(self.cfg.observations.window_frames, device=dev) + 1
        self._dt = self.cfg.scene.control_dt_s
        self._max_steps = (
            None
            if self.cfg.terminations.max_episode_s is None
            else round(self.cfg.terminations.max_episode_s / self._dt)
        )

    def _init_buffers(self) -> None:
        n, j, h, dev = (
            self.num_envs,
            self.robot.num_joints,
            self.cfg.observations.critic_history,
            self.device,
        )
        zeros_l = lambda: torch.zeros(n, dtype=torch.long, device=dev)  # noqa: E731
        zeros_b = lambda: torch.zeros(n, dtype=torch.bool, device=dev)  # noqa: E731
        self.clip, self.frame, self.episode_steps = zeros_l(), zeros_l(), zeros_l()
        self._fresh = ~zeros_b()  # slots never written yet
        self.fallen_start, self.recovering, self.episode_start = zeros_b(), zeros_b(), zeros_b()
        self.prev_action = torch.zeros(n, j, device=dev)
        self.prev_joint_vel = torch.zeros(n, j, device=dev)
        self.proprio_hist = torch.zeros(n, h, STATE_DIM, device=dev)
        self.action_hist = torch.zeros(n, h, j, device=dev)
        self.default_joint_pos = torch.tensor(
            self.robot.default_joint_pos_rad, dtype=torch.float32, device=dev
        ).repeat(n, 1)

    @property
    def _randomize(self) -> bool:
        return self.cfg.randomization.enabled and not self.cfg.eval_mode

    def _init_randomization(self) -> None:
        n, rc, dev = self.num_envs, self.cfg.randomization, self.device
        self.startup = rnd.sample_startup(n, self.robot.num_joints, rc, self.gen)
        self.events = Events(
            n,
            rc,
            self.cfg.observations,
            self._dt,
            self.gen,
            dev,
            self._wrench_bodies,
            any_due=self.sim.may_write,
        )
        if not self._randomize:
            return
        torso, *wrists = self._wrench_bodies.tolist()
        rnd.apply_startup(self.sim, self.startup, torso, tuple(wrists), rc.restitution_as_damping)
        self.default_joint_pos += self.startup.joint_default_offset_rad.to(dev)

    @property
    def fallen_bank(self) -> FallenBank:
        """The settled fallen poses (on the env's device), built on first use."""
        if self._bank is None:
            bank = FallenBank.build(self.scene, self.cfg.fallen, self._seed)
            self._bank = bank.to(self.device)
        return self._bank

    @property
    def _fallen_starts(self) -> bool:
        """Whether training episodes may start fallen (fixed by the config)."""
        return self._randomize and self.cfg.fallen.fraction > 0

    # Public API ---------------------------------------------------------------------------
    @torch.no_grad()
    def reset(self) -> Observation:
        """Reset every environment onto freshly sampled clips; return the first observation."""
        every = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self._resample(every)
        return self._observe(self._robot_state())

    @torch.no_grad()
    def set_motion(
        self,
        env_ids: torch.Tensor,
        clip_ids: torch.Tensor,
        start_frames: torch.Tensor,
        fallen: torch.Tensor | bool = False,
    ) -> Observation:
        """Play clip `clip_ids` (B,) from local frame `start_frames` (B,) in envs `env_ids` (B,).

        With `fallen` (bool or (B,) bool) the env starts from a fallen pose under the reference's
        start, as the Fall split needs. Returns the observation of all environments.
        """
        ids = env_ids.to(self.device)
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[ids] = True
        fallen_b = torch.as_tensor(fallen, device=self.device).expand(len(ids))
        full = lambda cur, new: cur.clone().index_copy_(0, ids, new.to(cur))  # noqa: E731
        fallen_n = full(torch.zeros_like(mask), fallen_b)
        clips, starts = full(self.clip, clip_ids), full(self.frame, start_frames)
        self._reset_envs(mask, clips, starts, fallen_n, bool(fallen_n.any()))
        return self._observe(self._robot_state())

    def set_fallen_curriculum(self, max_inclination_rad: float) -> None:
        """Ceiling on the trunk inclination of new fallen starts (0 upright .. pi/2 prone)."""
        self.fallen_max_inclination_rad = float(max_inclination_rad)

    @torch.no_grad()
    def step(self, action: torch.Tensor) -> tuple[Observation, torch.Tensor, torch.Tensor, dict]:
        """Apply actions (N, 29) for one control period (PD target = default + scale * a).

        With `cfg.auto_reset`, finished envs are reset before the observation is made, so the
        returned observation is the first of their new episode (`episode_start` True); `info`
        always describes the step that just ended.

        Returns:
            The observation, reward (N,), done (N,) bool and info with:
            `reward_terms` {term: (N,)} weighted, gated and scaled (they sum to the reward);
            `reward_raw` {term: (N,)} unweighted (tracking kernels in (0, 1], penalty values);
            `errors` {tracking term: (N,)} squared errors; `terminations` {name: (N,) bool};
            `terminated`, `time_out`, `done` (N,) bool; `recovery_gate` (N,);
            `recovering`, `fallen_start` (N,) bool; `clip_id`, `frame` (local reference frame
            compared), `episode_steps` (N,) long; `robot_body_pos_w`, `ref_body_pos_w`
            (N, 14, 3) tracked bodies; `robot_root_pos_w`, `ref_root_pos_w`,
            `robot_root_lin_vel_w`, `ref_root_lin_vel_w` (N, 3); `robot_joint_pos`,
            `ref_joint_pos` (N, 29).
        """
        action = action.to(self.device, torch.float32)
        if self._randomize:
            self.events.physics(self.sim)
        self.sim.step(self.default_joint_pos + self._scale * action)
        self.frame += 1
        self.episode_steps += 1
        robot = self._robot_state()
        ref = self.lib.state(self.lib.global_frames(self.clip, self.frame))
        robot_b = rw.in_root_frame(robot)
        reward, info = self._reward_and_done(robot, ref, action, robot_b)
        # A copy: resets zero rows of prev_action in place, never the caller's tensor.
        self.prev_action, self.prev_joint_vel = action.clone(), robot.joint_vel
        done = info["done"]
        self.episode_start = torch.zeros_like(done)
        if self.cfg.auto_reset and self.sim.may_write(done):
            # Whatever `done` holds (on a GPU): resampled where done, unchanged elsewhere.
            self._resample(done)
            robot = self._robot_state()
            ref = self.lib.state(self.lib.global_frames(self.clip, self.frame))
            robot_b = rw.in_root_frame(robot)
        self.events.mask()
        return self._observe(robot, action, ref, robot_b), reward, done, info

    def robot_state(self) -> TrackState:
        """The robot's current state on the tracked bodies (all envs)."""
        return self._robot_state()

    def reference_state(self) -> TrackState:
        """The reference at each env's current frame (what rewards compare against)."""
        return self.lib.state(self.lib.global_frames(self.clip, self.frame))

    def state_dict(self) -> dict | None:
        """What a bit-for-bit resume needs (None if the simulator cannot save its state)."""
        return env_state(self)

    def load_state_dict(self, state: dict) -> None:
        """Continue from `state_dict` (same config, corpus, env count and seed)."""
        load_env_state(self, state)

    def close(self) -> None:
        """Release the simulator."""
        self.sim.close()

    # Internals ----------------------------------------------------------------------------
    def _resample(self, mask: torch.Tensor) -> None:
        """Fresh clips, start frames and fallen draws for every env; applied where `mask`."""
        clips, starts = self.sampler.sample(self.num_envs)
        fallen = torch.zeros_like(mask)
        if self._fallen_starts:
            u = rnd.uniform(self.gen, (self.num_envs,), (0.0, 1.0), self.device)
            fallen = ~self.lib.is_terrain[clips] & (u < self.cfg.fallen.fraction)
        self._reset_envs(mask, clips, starts, fallen, self._fallen_starts)

    def _reset_envs(
        self,
        mask: torch.Tensor,
        clips: torch.Tensor,
        starts: torch.Tensor,
        fallen: torch.Tensor,
        place: bool,
    ) -> None:
        """Start new episodes where `mask` (N,); clips, starts, fallen (N,) hold every env's.

        `place` (a host bool, fixed by the config) says whether fallen poses are drawn at all.
        """
        g = self.lib.global_frames(clips, starts)
        starts = g - self.lib.clip_start[clips]
        qpos, qvel = self.lib.qpos[g], self.lib.qvel[g]
        if self._randomize:
            qpos = rnd.reset_noise(
                qpos, self._jq, self._hard_limits, self.cfg.randomization, self.gen
            )
        fallen = fallen & mask
        if place and self.sim.may_write(fallen):
            bank = self.fallen_bank.sample(self.num_envs, self.fallen_max_inclination_rad, self.gen)
            yaw = rnd.uniform(self.gen, (self.num_envs,), (-torch.pi, torch.pi), self.device)
            placed = place_fallen(bank, qpos[:, 0:2], yaw)
            qpos = torch.where(fallen[:, None], placed, qpos)
            qvel = torch.where(fallen[:, None], torch.zeros_like(qvel), qvel)
        # Boxes are rebuilt at resample only, and only where terrain comes or goes
        # (flat to flat keeps every slot parked).
        terrain = self.lib.is_terrain
        rebuild = mask & (terrain[clips] | terrain[self.clip] | self._fresh)
        lib = self.lib
        if self.sim.may_write(rebuild):
            self.sim.set_boxes(
                rebuild, lib.box_centers[clips], lib.box_quats[clips], lib.box_half[clips]
            )
            self._fresh = self._fresh & ~rebuild
        self.sim.set_state(mask, qpos, qvel)
        rows = lambda x: mask.view(-1, *([1] * (x.dim() - 1)))  # noqa: E731
        self.clip, self.frame = (
            torch.where(mask, clips, self.clip),
            torch.where(mask, starts, self.frame),
        )
        self.episode_steps = self.episode_steps.masked_fill(mask, 0)
        self.fallen_start = torch.where(mask, fallen, self.fallen_start)
        self.recovering = torch.where(mask, fallen, self.recovering)
        self.episode_start = self.episode_start | mask
        self.prev_action = self.prev_action.masked_fill(rows(self.prev_action), 0.0)
        self.prev_joint_vel = torch.where(rows(qvel), qvel[:, self._jd], self.prev_joint_vel)
        self.proprio_hist = self.proprio_hist.masked_fill(rows(self.proprio_hist), 0.0)
        self.action_hist = self.action_hist.masked_fill(rows(self.action_hist), 0.0)
        self.events.redraw_mask(mask)

    def _robot_state(self) -> TrackState:
        xpos, cvel = self.sim.xpos, self.sim.cvel
        com = self.sim.subtree_com[:, self._root_body : self._root_body + 1]
        lin, ang = body_velocity_w(xpos[:, self._tracked], cvel[:, self._tracked], com)
        qpos, qvel = self.sim.qpos, self.sim.qvel
        return TrackState(
            xpos[:, self._tracked],
            self.sim.xquat[:, self._tracked],
            self.sim.xmat[:, self._tracked],
            lin,
            ang,
            qpos[:, self._jq],
            qvel[:, self._jd],
            self.idx.root,
        )

    def _reward_and_done(self, robot: TrackState, ref: TrackState, action: torch.Tensor, robot_b):
        """Every reward term, the recovery gate, terminations; returns reward (N,) and info."""
        cfg, rc = self.cfg, self.cfg.rewards
        errors = rw.tracking_errors(robot, ref, self.idx, robot_b)
        contacts = self.sim.sensordata[:, self.scene_info.sensor_slices["self_contacts"]]
        terms = rw.tracking_rewards(errors, rc) | rw.penalty_terms(
            action,
            self.prev_action,
            robot,
            self.prev_joint_vel,
            self._limits,
            contacts.sum(-1),
            self._ankles,
            self._dt,
        )
        gate = rw.recovery_gate(
            robot.root_pos_w[:, 2],
            ref.root_pos_w[:, 2],
            rc.gate_height_ratio_low,
            rc.gate_height_ratio_high,
        )
        gate = torch.where(self.recovering, gate, torch.ones_like(gate))
        self.recovering &= gate < 1.0
        reward, weighted = rw.combine(terms, rc, gate, self._dt if rc.scale_by_control_dt else 1.0)
        dev_terms = deviation_terms(robot, ref, self.idx, cfg.terminations, self.recovering)
        terminated = torch.stack(list(dev_terms.values())).any(0) & cfg.terminations.enabled
        last = self.lib.clip_len[self.clip] - 1
        timed_out = time_out(self.frame, last, self.episode_steps, self._max_steps)
        info = {
            "reward_terms": weighted,
            "reward_raw": terms,
            "errors": errors,
            "terminations": dev_terms,
            "terminated": terminated,
            "time_out": timed_out,
            "done": terminated | timed_out,
            "recovery_gate": gate,
        }
        return reward, info | self._eval_info(robot, ref)

    def _eval_info(self, robot: TrackState, ref: TrackState) -> dict[str, torch.Tensor]:
        """What evaluation reads every step (see `step`)."""
        root = self.idx.root
        return {
            "recovering": self.recovering.clone(),
            "fallen_start": self.fallen_start.clone(),
            "clip_id": self.clip.clone(),
            "frame": self.frame.clone(),
            "episode_steps": self.episode_steps.clone(),
            "robot_body_pos_w": robot.body_pos_w,
            "ref_body_pos_w": ref.body_pos_w,
            "robot_root_pos_w": robot.root_pos_w,
            "ref_root_pos_w": ref.root_pos_w,
            "robot_root_lin_vel_w": robot.body_lin_vel_w[:, root],
            "ref_root_lin_vel_w": ref.body_lin_vel_w[:, root],
            "robot_joint_pos": robot.joint_pos,
            "ref_joint_pos": ref.joint_pos,
        }

    def _observe(
        self,
        robot: TrackState,
        action: torch.Tensor | None = None,
        ref_now: TrackState | None = None,
        robot_b=None,
    ) -> Observation:
        local = self.frame[:, None] + self._window_offsets
        g = self.lib.global_frames(self.clip, local)
        root = self.idx.root
        clean = reference_window_from_static(
            self.lib.window_static[g],
            self.lib.body_pos_w[g, root],
            self.lib.body_mat_w[g, root],
            robot.root_pos_w,
            robot.root_mat_w,
        )
        train = not self.cfg.eval_mode
        noise_b = self.cfg.observations.window_noise
        noise = (
            rnd.uniform(self.gen, tuple(clean.shape), (-noise_b, noise_b), self.device)
            if train
            else torch.zeros((), device=self.device)
        )
        window = noisy_masked_window(
            clean,
            noise,
            self.events.visible & train,
            self.robot.num_joints,
        )
        torso_acc = self.sim.sensordata[:, self.scene_info.sensor_slices["torso_acc"]]
        state = proprioception(
            robot.root_mat_w,
            self._imu_mat_b,
            robot.body_ang_vel_w[:, root],
            torso_acc,
            robot.joint_pos - self.default_joint_pos,
            robot.joint_vel,
        )
        self.proprio_hist = torch.cat([state[:, None], self.proprio_hist[:, :-1]], 1)
        if action is not None:
            # A reset env's history restarts empty: its last action belongs to the old episode.
            fresh = (~self.episode_start)[:, None].float()
            self.action_hist = torch.cat([(action * fresh)[:, None], self.action_hist[:, :-1]], 1)
        if ref_now is None:
            ref_now = self.lib.state(self.lib.global_frames(self.clip, self.frame))
        if robot_b is None:
            robot_b = rw.in_root_frame(robot)
        critic = critic_observation(
            clean, robot, ref_now, self.proprio_hist, self.action_hist, robot_b
        )
        return Observation(
            window, state, self.prev_action.clone(), critic, self.episode_start.clone(), clean
        )
