"""DAgger (Ross et al. 2011): a student acts, teachers label every state it visits.

The student (the Behavior World Model, or the MLP baseline) acts in the tracking environment
with its usual inputs c_t, s_t, a_{t-1}; at every step each teacher also acts on the same state,
and with probability beta (decaying per iteration) the teacher's action is executed instead of
the student's. The update is the PPO update's machinery with the imitation loss in place of the
surrogate: sequence-level over whole segments of environment minibatches, each recomputed with
gradients and attached to the detached KV prefix saved at the segment's start, plus the Eq. (2)
world-model terms computed by the same `evaluate` and `aux_loss` the PPO update uses.

Imitation loss: squared error of the student's action mean to the teacher's action, summed over
the 29 joints and averaged over steps (MSE on the mean); the state-independent log-std is fit
separately by the Gaussian log-likelihood of the teacher's action with the mean detached, so the
exploration noise a later PPO fine-tuning starts from is the student's own residual error.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Protocol

import torch
from torch import Tensor

from bwm.model.heads import action_log_prob
from bwm.state import Observation, TrackState
from bwm.train.distill_config import DistillCfg, beta_at, learning_rate_at
from bwm.train.policies import Act
from bwm.train.rollout import Segment, collect
from bwm.train.runner import Runner, _check_finite


class Teacher(Protocol):
    """What a teacher offers: the evaluation's peer-policy interface."""

    name: str

    def reset(self, mask: Tensor) -> None:
        """Temporal reset of the environments in `mask`, bool (B,)."""

    def act(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """Action (B, 29) in bwm's action space."""


def as_observation(obs) -> Observation:
    """The runner's observation mapping as the `Observation` teachers read."""
    if isinstance(obs, Observation):
        return obs
    return Observation(**{f.name: obs[f.name] for f in dataclasses.fields(Observation)})


def tracking_reward(info: dict) -> Tensor:
    """The step's tracking reward: the weighted terms that have an error, summed, (N,)."""
    terms = info["reward_terms"]
    return sum(terms[name] for name in info["errors"] if name in terms)


def _states(env) -> tuple[Any, Any]:  # None, None for envs without kinematic states
    if not hasattr(env, "robot_state"):
        return None, None
    return env.robot_state(), env.reference_state()


def label(env, teachers: list[Teacher], choice: Tensor | None, obs) -> Tensor:
    """Every teacher acts on the current state; each env keeps its clip's teacher, (N, 29).

    All teachers see every step (they may keep a history); `choice` (C,) names the teacher of
    each clip and is None with a single teacher.
    """
    o = as_observation(obs)
    robot, ref = _states(env)
    actions = []
    for teacher in teachers:
        teacher.reset(o.episode_start)
        actions.append(teacher.act(o, robot, ref).to(o.state.device, torch.float32))
    if len(actions) == 1:
        return actions[0]
    assert choice is not None, "several teachers need the per-clip choice"
    k = choice.to(o.state.device)[env.clip]
    return torch.stack(actions)[k, torch.arange(len(k), device=k.device)]


class DAggerActor:
    """The rollout's policy: the student, its teacher labels, and beta mixing.

    It offers the `prefix` and `act` calls `bwm.train.rollout.collect` expects; the labels and
    which actor was executed travel in `Act.extras` (`teacher_action`, `teacher_acted`).
    """

    def __init__(self, student, teachers: list[Teacher], env, choice: Tensor | None) -> None:
        self.student, self.teachers, self.env, self.choice = student, teachers, env, choice
        self.beta = 1.0
        self.seconds = {"student": 0.0, "teacher": 0.0}

    def prefix(self):
        """The student's detached state before the segment."""
        return self.student.prefix()

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator) -> Act:
        """The student's step, the teachers' labels, and the executed action."""
        t0 = time.perf_counter()
        out = self.student.act(obs, generator)
        t1 = time.perf_counter()
        target = label(self.env, self.teachers, self.choice, obs)
        t2 = time.perf_counter()
        self.seconds["student"] += t1 - t0
        self.seconds["teacher"] += t2 - t1
        n = target.shape[0]
        by_teacher = torch.rand(n, generator=generator, device=generator.device) < self.beta
        action = torch.where(by_teacher.to(target.device)[:, None], target, out.mean)
        labels = {"teacher_action": target, "teacher_acted": by_teacher.to(target.device)}
        return out._replace(
            action=action,
            log_prob=action_log_prob(action, out.mean, out.log_std),
            extras=(out.extras or {}) | labels,
        )


def imitation_losses(mean: Tensor, log_std: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
    """(MSE of the mean summed over joints, NLL of the target with the mean detached).

    Args:
        mean: Student action means, (..., A).
        log_std: Student action log-stds, (..., A).
        target: Teacher actions, (..., A).
    """
    mse = (mean - target).square().sum(-1).mean()
    nll = -action_log_prob(target, mean.detach(), log_std).mean()
    return mse, nll


@torch.no_grad()
def score_teachers(env, teachers: list[Teacher], max_steps: int) -> Tensor:
    """Mean tracking reward per step of each teacher on each clip, (C, K).

    Each clip plays from frame 0 for up to `max_steps` steps (shorter clips to their end) under
    the environment's own physics and randomization; after a termination the clip scores 0 for
    its remaining steps, so a teacher that falls loses to one that does not.
    """
    num_clips, n = len(env.lib.clip_len), env.num_envs
    scores = torch.zeros(num_clips, len(teachers))
    for k, teacher in enumerate(teachers):
        for first in range(0, num_clips, n):
            clips = torch.arange(first, min(first + n, num_clips))
            scores[clips, k] = _score_chunk(env, teacher, clips, max_steps)
    return scores


def _score_chunk(env, teacher: Teacher, clips: Tensor, max_steps: int) -> Tensor:
    b = len(clips)
    steps = (env.lib.clip_len[clips].cpu() - 1).clamp(max=max_steps).clamp(min=1)
    obs = env.set_motion(torch.arange(b), clips.to(env.device), torch.zeros(b, dtype=torch.long))
    teacher.reset(torch.ones(env.num_envs, dtype=torch.bool))
    alive, total = torch.ones(b, dtype=torch.bool), torch.zeros(b)
    for t in range(int(steps.max())):
        robot, ref = _states(env)
        obs, _, done, info = env.step(teacher.act(obs, robot, ref))
        teacher.reset(obs.episode_start)
        counted = alive & (t < steps)
        total += torch.where(counted, tracking_reward(info)[:b].cpu(), 0.0)
        alive &= ~done[:b].cpu()
    return total / steps


class DistillRunner(Runner):
    """The PPO runner's loop, checkpoints and resume, with DAgger's collection and update."""

    def __init__(
        self,
        dcfg: DistillCfg,
        env,
        policy,
        teachers: list[Teacher],
        choice: Tensor | None = None,
        scores: Tensor | None = None,
        **kw,
    ) -> None:
        if hasattr(policy, "rollout_r_safe"):  # the BWM: act and learn through the filter
            policy.rollout_r_safe, policy.controller = dcfg.filter_r_safe, None
        super().__init__(dcfg.train_cfg(), env, policy, **kw)
        self.dcfg, self.teachers, self.choice, self.scores = dcfg, teachers, choice, scores
        self.actor = DAggerActor(policy, teachers, env, choice)
        self.samples = 0

    def collect(self) -> Segment:
        """One segment under the mixture of this iteration's beta."""
        self.actor.beta = beta_at(self.dcfg, self.iteration)
        self.actor.seconds = dict.fromkeys(self.actor.seconds, 0.0)
        cpu = self.device.type == "cpu"
        threads = (self.cfg.num_threads, self.cfg.rollout_torch_threads) if cpu else None
        t0 = time.perf_counter()
        seg, self.obs = collect(
            self.env, self.actor, self.obs, self.dcfg.steps_per_env, self.generator, threads
        )
        self._collect_s = time.perf_counter() - t0
        _check_finite(
            {k: seg.data[k] for k in ("state", "window", "teacher_action")},
            f"rollout of iteration {self.iteration}",
            self.last_good,
        )
        self._threads(self.cfg.num_threads)
        return seg

    def update(self, seg: Segment) -> dict[str, float]:
        """Epochs of whole-segment minibatches: imitation + Eq. (2) world-model terms."""
        self.lr = learning_rate_at(self.dcfg, self.iteration)
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr
        t0 = time.perf_counter()
        n, sums, count = seg.data["state"].shape[0], {}, 0
        for _ in range(self.dcfg.num_epochs):
            perm = torch.randperm(n, generator=self.generator, device=self.device)
            for ids in perm.chunk(self.dcfg.num_minibatches):
                for k, v in self._imitation_minibatch(seg, ids).items():
                    sums[k] = sums.get(k, 0.0) + v.detach()
                count += 1
        stats = {k: float(v) / count for k, v in sums.items()}
        self.samples += seg.data["state"].shape[0] * seg.data["state"].shape[1]
        return stats | self._collect_stats(seg, time.perf_counter() - t0)

    def _imitation_minibatch(self, seg: Segment, ids: Tensor) -> dict[str, Tensor]:
        data, prefix = seg.select(ids)
        ev = self.policy.evaluate(data, prefix)
        mse, nll = imitation_losses(ev.mean, ev.log_std, data["teacher_action"])
        aux = self.policy.aux_loss(ev.aux)
        loss = mse + (nll if self.dcfg.fit_log_std else 0.0) + aux
        _check_finite({"loss": loss}, f"iteration {self.iteration}", self.last_good)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.dcfg.max_grad_norm)
        self.optimizer.step()
        stats = {"loss/action_mse": mse, "loss/log_std_nll": nll, "loss/aux_total": aux}
        return stats | {f"loss/{k}": v for k, v in ev.aux.items()}

    def _collect_stats(self, seg: Segment, update_s: float) -> dict[str, float]:
        d, sec = seg.data, self.actor.seconds
        own = ~d["teacher_acted"]
        err = (d["mean"] - d["teacher_action"]).square().sum(-1)
        return {
            "distill/beta": self.actor.beta,
            "distill/learning_rate": self.lr,
            "distill/teacher_share": float(d["teacher_acted"].float().mean()),
            # The student's error on the states it reached by itself: what DAgger closes.
            "distill/on_policy_mse": float(err[own].mean()) if bool(own.any()) else float("nan"),
            "distill/samples": float(self.samples),
            "perf/teacher_s": sec["teacher"],
            "perf/student_s": sec["student"],
            "perf/sim_s": self._collect_s - sec["teacher"] - sec["student"],
            "perf/distill_update_s": update_s,
        }

    # ---- checkpoints -----------------------------------------------------------------------
    def state(self) -> dict:
        """The runner's state plus the teachers', their per-clip choice and the sample count."""
        return super().state() | {
            "distill_cfg": self.dcfg,
            "teacher_names": [t.name for t in self.teachers],
            "teacher_choice": self.choice,
            "teacher_scores": self.scores,
            "teacher_state": [_teacher_state(t) for t in self.teachers],
            "samples": self.samples,
        }

    def resume(self, path) -> None:
        """Continue a distillation run (see `Runner.resume`)."""
        super().resume(path)
        from bwm.checkpoint import load_checkpoint

        self.samples = load_checkpoint(path, self.device).get("samples", 0)

    def _load_local(self, local: dict | None) -> None:
        """Continue the episodes where every teacher can restore its history, else start anew."""
        saved = None if local is None else local.get("teacher_state")
        exact = saved is not None and all(s is not None for s in saved)
        if local is not None and not exact:
            local = dict(local, env=None)
        super()._load_local(local)
        if exact:
            for teacher, state in zip(self.teachers, saved, strict=True):
                teacher.load_state_dict(state)  # ty: ignore[missing-attribute]


def _teacher_state(teacher: Any):
    return teacher.state_dict() if hasattr(teacher, "state_dict") else None
