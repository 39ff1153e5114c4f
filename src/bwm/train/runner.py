"""The training loop: collect a segment, update with sequence-level PPO, log, checkpoint.

Sequence-level update (paper 3.5): minibatches are sets of environments with their whole
segment; each is recomputed with gradients by the policy's `evaluate`, attached to the detached
prefix saved at the segment's start, so the attention context in the update is exactly the one
the policy acted under (the first epoch's ratio is 1 to rounding).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import torch
from torch import Tensor

from bwm.checkpoint import code_version, load_checkpoint, save_checkpoint
from bwm.train import distributed as dist
from bwm.train.config import TrainCfg
from bwm.train.gae import compute_gae
from bwm.train.ppo import adapt_learning_rate, gaussian_kl, surrogate_loss, value_loss
from bwm.train.rollout import Segment, as_obs_dict, collect, value_segment
from bwm.train.schedule import FallenCurriculum, should_switch
from bwm.train.stats import rollout_stats, to_host


def rank_path(path: Path, rank: int) -> Path:
    """Where rank `rank` keeps its part of checkpoint `path` (`model_000010.rank1.pt`)."""
    return path.with_name(f"{path.stem}.rank{rank}{path.suffix}")


class NonFiniteError(RuntimeError):
    """A tensor became NaN or inf; training stopped and the last good checkpoint is kept."""


def _check_finite(named: dict[str, Tensor], where: str, last_good: Path | None) -> None:
    # One host sync per call; called a few times per iteration, never per step.
    flags = torch.stack([torch.isfinite(t).all() for t in named.values()])
    if not bool(flags.all()):
        bad = [n for n, ok in zip(named, flags.tolist(), strict=True) if not ok]
        keep = f"; the last good checkpoint is {last_good}" if last_good else ""
        raise NonFiniteError(f"non-finite values in {', '.join(bad)} ({where}){keep}")


class Runner:
    """Owns the environment, the actor-critic, the optimiser and the run's bookkeeping."""

    def __init__(
        self,
        cfg: TrainCfg,
        env,
        policy,
        *,
        corpus_hash: str = "",
        training_clips: dict | None = None,
        writer=None,
        obs: dict | None = None,
        make_env=None,
    ) -> None:
        """The runner of one run.

        `training_clips` is the record of the clips trained on (`bwm.motion.fingerprint`),
        stored in every checkpoint for `bwm eval`'s check. `make_env(phase, ceiling_rad)`
        builds the environment of a schedule phase (needed only when `cfg.schedule` is on);
        `obs` is `env`'s first observation if already reset.
        """
        self.cfg, self.env, self.policy, self.writer = cfg, env, policy, writer
        self.make_env, self.phase = make_env, 1
        self.curriculum = FallenCurriculum(cfg.curriculum, cfg.env.fallen.max_inclination_rad)
        self.corpus_hash, self.training_clips = corpus_hash, training_clips
        self.device = torch.device(cfg.device)
        # fused: one kernel over all parameters; on the CPU 5x faster than the per-tensor loop.
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.ppo.learning_rate, fused=True)
        self.lr = cfg.ppo.learning_rate
        self.generator = torch.Generator(device=self.device).manual_seed(cfg.seed + dist.rank())
        self.iteration = 0
        self.last_good: Path | None = None
        self.history: list[dict[str, float]] = []
        dist.broadcast_parameters(policy)
        self.obs = as_obs_dict(obs if obs is not None else env.reset())
        self.episode_sums = self._zero_episode_sums()
        # The first segment is collected under the statistics of the first observation.
        self.policy.update_normalizers(self.obs, dist.sum_fn())

    def _zero_episode_sums(self) -> dict[str, Tensor]:
        """Running per-episode sums of the reward and of the tracking reward, (N,) each."""
        zeros = torch.zeros(self.obs["state"].shape[0], device=self.device)
        return {"return": zeros, "tracking_return": zeros.clone()}

    # ---- one iteration -------------------------------------------------------------------
    def advantages(self, seg: Segment) -> tuple[Tensor, Tensor]:
        """Value the segment, then GAE with time-outs bootstrapped (a time-out is not a failure)."""
        last_value = value_segment(self.policy.critic, seg)
        d, ppo = seg.data, self.cfg.ppo
        _check_finite({"value": d["value"]}, f"values, iteration {self.iteration}", self.last_good)
        reward = d["reward"]
        if "time_out" in d:
            reward = reward + ppo.gamma * d["value"] * d["time_out"].to(reward.dtype)
        return compute_gae(reward, d["value"], d["done"], last_value, ppo.gamma, ppo.lam)

    def update(self, seg: Segment) -> dict[str, float]:
        """PPO epochs over environment minibatches; returns mean losses and statistics."""
        ppo = self.cfg.ppo
        adv, returns = self.advantages(seg)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        n = adv.shape[0]
        sums: dict[str, Tensor] = {}
        count = 0
        for _ in range(ppo.num_epochs):
            perm = torch.randperm(n, generator=self.generator, device=self.device)
            for ids in perm.chunk(ppo.num_minibatches):
                stats = self._minibatch(seg, ids, adv[ids], returns[ids])
                for k, v in stats.items():
                    sums[k] = sums.get(k, 0.0) + v.detach()
                count += 1
        return to_host({k: v / count for k, v in sums.items()})

    def _minibatch(self, seg: Segment, ids: Tensor, adv: Tensor, returns: Tensor) -> dict:
        ppo = self.cfg.ppo
        data, prefix = seg.select(ids)
        ev = self.policy.evaluate(data, prefix)
        surrogate, ratio = surrogate_loss(ev.log_prob, data["log_prob"], adv, ppo.clip_param)
        v_loss = value_loss(ev.value, data["value"], returns, ppo.clip_param)
        entropy = ev.entropy.mean()
        aux = self.policy.aux_loss(ev.aux)
        loss = surrogate + ppo.value_loss_coef * v_loss - ppo.entropy_coef * entropy + aux
        warming_up = self.iteration < self.cfg.critic_warmup_iterations
        if warming_up:  # only the critic's parameters receive a gradient
            loss = ppo.value_loss_coef * v_loss
        _check_finite({"loss": loss}, f"iteration {self.iteration}", self.last_good)
        with torch.no_grad():
            kl = dist.mean(gaussian_kl(data["mean"], data["log_std"], ev.mean, ev.log_std))
        if not warming_up:
            self.lr = adapt_learning_rate(self.lr, float(kl), ppo.desired_kl, ppo.lr_bounds)
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        dist.average_gradients(self.policy)
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), ppo.max_grad_norm)
        self.optimizer.step()
        stats = {
            "loss/surrogate": surrogate,
            "loss/value": v_loss,
            "loss/entropy": entropy,
            "loss/aux_total": aux,
            "ppo/kl": kl,
            "ppo/ratio_mean": ratio.mean(),
            "ppo/ratio_max_dev": (ratio - 1).abs().max(),
        }
        stats.update({f"loss/{k}": v for k, v in ev.aux.items()})
        return stats

    def _threads(self, n: int) -> None:
        if self.device.type == "cpu":
            torch.set_num_threads(n)

    def collect(self) -> Segment:
        """One rollout segment from the current observation (one torch thread on the CPU)."""
        cpu = self.device.type == "cpu"
        threads = (self.cfg.num_threads, self.cfg.rollout_torch_threads) if cpu else None
        seg, self.obs = collect(
            self.env,
            self.policy,
            self.obs,
            self.cfg.ppo.num_steps_per_env,
            self.generator,
            threads,
        )
        _check_finite(
            {k: seg.data[k] for k in ("reward", "state", "window")},
            f"rollout of iteration {self.iteration}",
            self.last_good,
        )
        self._threads(self.cfg.num_threads)
        return seg

    def iterate(self) -> dict[str, float]:
        """Collect one segment and update; return the logged scalars."""
        t0 = time.perf_counter()
        seg = self.collect()
        t1 = time.perf_counter()
        stats = self.update(seg)
        # After the update, so a segment is collected and recomputed under the same statistics.
        self.policy.update_normalizers(seg.data, dist.sum_fn())
        t2 = time.perf_counter()
        _check_finite(
            dict(self.policy.named_parameters()), f"after update {self.iteration}", self.last_good
        )
        steps = seg.data["reward"].numel()
        stats.update(self._rollout_stats(seg))
        stats.update(
            {
                "perf/env_steps_per_s": steps * dist.world_size() / (t1 - t0),
                "perf/update_s": t2 - t1,
                "perf/iteration_s": t2 - t0,
                "perf/policy_steps_per_s": steps * dist.world_size() / (t2 - t0),
                "ppo/learning_rate": self.lr,
            }
        )
        self.iteration += 1
        return stats

    def _rollout_stats(self, seg: Segment) -> dict[str, float]:
        """The segment's logged scalars (`bwm.train.stats.rollout_stats`), read once."""
        stats, self.episode_sums = rollout_stats(seg, self.episode_sums)
        return stats

    # ---- the 3.5 schedule ----------------------------------------------------------------
    def advance_schedule(self, stats: dict[str, float]) -> dict[str, float]:
        """After an iteration: feed the curriculum, switch phase when due; returns the log."""
        # Fallen starts exist in phase 2, or throughout without a schedule.
        fallen_phase = self.phase == 2 or not self.cfg.schedule.enabled
        if (
            fallen_phase
            and "fallen/episodes" in stats
            and self.curriculum.update(stats["fallen/episodes"], stats["fallen/recovered"])
        ):
            self._hand_ceiling()
        if should_switch(self.cfg.schedule, self.phase, self.iteration, stats):
            self.enter_phase(2)
        out = {
            "fallen/max_inclination_rad": self.curriculum.ceiling_rad,
            "schedule/phase": self.phase,
        }
        rate = self.curriculum.rate()
        return out if rate is None else out | {"fallen/recovery_rate": rate}

    def _hand_ceiling(self) -> None:
        setter = getattr(self.env, "set_fallen_curriculum", None)
        if setter is not None:
            setter(self.curriculum.ceiling_rad)

    def enter_phase(self, phase: int) -> None:
        """Rebuild the environment for schedule `phase` and start fresh episodes in it."""
        if self.make_env is None:
            raise RuntimeError("the schedule needs the runner's make_env to rebuild the env")
        old, self.env = self.env, self.make_env(phase, self.curriculum.ceiling_rad)
        if hasattr(old, "close"):
            old.close()
        self.phase = phase
        self.obs = as_obs_dict(self.env.reset())
        if hasattr(self.policy, "set_num_envs"):
            self.policy.set_num_envs(self.obs["state"].shape[0])
        self.episode_sums = self._zero_episode_sums()

    # ---- the run -------------------------------------------------------------------------
    def learn(self, progress=None) -> list[dict[str, float]]:
        """Run until `cfg.iterations`; checkpoint every `save_interval` and at the end."""
        while self.iteration < self.cfg.iterations:
            stats = self.iterate()
            stats.update(self.advance_schedule(stats))
            self.history.append(stats)
            if self.writer is not None and dist.rank() == 0:
                for k, v in stats.items():
                    self.writer.add_scalar(k, v, self.iteration)
            if progress is not None:
                progress(self.iteration, stats)
            if (
                self.iteration % self.cfg.save_interval == 0
                or self.iteration == self.cfg.iterations
            ):
                self.save(self.cfg.out_dir / f"model_{self.iteration:06d}.pt")
        return self.history

    def local_state(self) -> dict:
        """This rank's part of the run: its environments, their episodes and its random streams."""
        return {
            "generator": self.generator.get_state(),
            "rollout_state": self.policy.rollout_state(),
            "obs": self.obs,
            "episode_sums": self.episode_sums,
            "env": self.env.state_dict() if hasattr(self.env, "state_dict") else None,
        }

    def state(self) -> dict:
        """Everything a bit-for-bit resume needs (of rank 0's environments, under torchrun)."""
        return {
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "lr": self.lr,
            "iteration": self.iteration,
            "phase": self.phase,
            "curriculum": self.curriculum.state(),
            **self.local_state(),
            "history": self.history,
            "train_cfg": self.cfg,
            "train_cfg_dict": dataclasses.asdict(self.cfg),
            "corpus_hash": self.corpus_hash,
            "training_clips": self.training_clips,
            "code_version": code_version(),
        }

    def save(self, path: Path) -> Path | None:
        """Write a checkpoint and a `latest.pt` beside it; returns the path on rank 0.

        Under torchrun rank 0 writes the checkpoint and every other rank r writes its
        `local_state` beside it (`<name>.rank<r>.pt`), so each rank resumes its own episodes.
        """
        if dist.rank() != 0:
            local = self.local_state()
            for p in (path, path.parent / "latest.pt"):
                save_checkpoint(rank_path(p, dist.rank()), local)
            return None
        payload = self.state()
        save_checkpoint(path, payload)
        save_checkpoint(path.parent / "latest.pt", payload)
        self.last_good = path
        return path

    def resume(self, path: Path) -> None:
        """Continue the run saved in `path`.

        When the environment saved its state (`TrackingEnv` does) the episodes, the simulator,
        the policy's KV cache and every random stream continue, bit for bit on the CPU (tested
        on both backends; on a GPU not checked). Under torchrun each rank reads its own
        `<name>.rank<r>.pt`. Otherwise the weights, optimiser, learning rate and counters
        continue, and every episode restarts (a rank without its file also keeps its own
        random stream).
        """
        ck = load_checkpoint(path, self.device)
        self.policy.load_state_dict(ck["policy"])
        self.optimizer.load_state_dict(ck["optimizer"])
        self.lr, self.iteration, self.history = ck["lr"], ck["iteration"], ck["history"]
        if "curriculum" in ck:
            self.curriculum.load_state(ck["curriculum"])
        if ck.get("phase", 1) != self.phase:
            self.enter_phase(ck["phase"])
        self._load_local(self._local_checkpoint(Path(path), ck))
        self.last_good = Path(path)

    def _local_checkpoint(self, path: Path, ck: dict) -> dict | None:
        """Rank 0's part is in the checkpoint, rank r's in `<name>.rank<r>.pt` (None: absent)."""
        if dist.rank() == 0:
            return ck
        mine = rank_path(path, dist.rank())
        return load_checkpoint(mine, self.device, ("generator", "env")) if mine.is_file() else None

    def _load_local(self, local: dict | None) -> None:
        """Continue this rank's episodes and random stream from `local`, or start fresh ones."""
        if local is not None:
            self.generator.set_state(local["generator"])
        if local is not None and local["env"] is not None and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(local["env"])
            self.policy.load_rollout_state(local["rollout_state"])
            self.obs = local["obs"]
            self.episode_sums = local.get("episode_sums", self._zero_episode_sums())
        else:
            # The saved observation belongs to an environment state we cannot restore: start
            # fresh episodes (their episode_start flags also reset the policy's history).
            self.obs = as_obs_dict(self.env.reset())
            self.episode_sums = self._zero_episode_sums()

    def init_from(self, path: Path) -> None:
        """Start from another run's weights (fine-tuning); everything else is fresh.

        With `cfg.init_action_std` the exploration noise restarts at that std: a distilled
        student's std was fit to its imitation residuals, not chosen for exploration.
        """
        self.policy.load_state_dict(load_checkpoint(path, self.device)["policy"])
        if self.cfg.init_action_std is not None:
            with torch.no_grad():
                self.policy.action_log_std.fill_(math.log(self.cfg.init_action_std))
