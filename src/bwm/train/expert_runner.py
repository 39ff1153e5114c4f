"""`ExpertRunner`: the PPO runner with the expert's anchor, curricula, curve and timed saves.

On top of `Runner` (sequence PPO, critic warm-up, KL-adaptive rate, bit-exact resume):

- the rollout labels every state with the teacher (`AnchoredActor`) and the update adds the
  capped behaviour-cloning anchor, its weight decaying with the policy updates;
- the speed curriculum raises the fastest sampled copy when training episodes survive; the
  path-limit curriculum tightens the path termination as the validation path error falls;
- every `validation.interval_iterations` the validation clips are played (`validate`), a
  checkpoint is written and the learning curve (`curve.csv`, `curve.json`) rewritten;
- every checkpoint is written atomically: `latest.pt` every `checkpoint_minutes` of wall time
  (only the newest kept), `model_<iteration>.pt` and `latest.pt` at each validation and at the
  end; `best.pt` follows the selection rule of docs/expert.md;
- a resume continues bit for bit: the base runner's state plus the curricula, the counters, the
  torch and numpy global generators and the teacher's history; `log.jsonl` is cut back to the
  checkpoint's iterations and continued.
"""

from __future__ import annotations

import json
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from bwm.atomic import atomic_write_text
from bwm.checkpoint import load_checkpoint
from bwm.train.expert_config import ExpertCfg
from bwm.train.policies import Act
from bwm.train.rollout import Segment
from bwm.train.runner import Runner, _check_finite

CURVE_KEYS = (
    "iteration",
    "samples",
    "wall_s",
    "path_error_m",
    "path_sr",
    "sr",
    "mpkpe_mm",
    "falls",
    "path_limit_m",
    "max_speed",
    "anchor_weight",
)
"""Columns of `curve.csv` (per-clip path errors are in `curve.json`)."""


class AnchoredActor:
    """The rollout's policy: the expert acts (sampled), the teacher labels the same state."""

    def __init__(self, policy, teacher, env) -> None:
        self.policy, self.teacher, self.env = policy, teacher, env

    def prefix(self) -> None:
        """The MLP has no history."""
        return None

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator) -> Act:
        """The expert's sampled step, with `teacher_action` in its extras."""
        from bwm.train.distill import label

        out = self.policy.act(obs, generator)
        target = label(self.env, [self.teacher], None, obs)
        return out._replace(extras={"teacher_action": target})


class SpeedCurriculum:
    """Index of the fastest sampled speed, raised when training episodes survive."""

    def __init__(self, cfg, speeds: tuple[float, ...]) -> None:
        self.cfg, self.speeds = cfg, tuple(sorted(speeds))
        self.stage = 0 if cfg.enabled else len(self.speeds) - 1
        self.window: deque[tuple[float, float]] = deque(maxlen=cfg.window_iterations)

    @property
    def max_speed(self) -> float:
        """The fastest speed sampled now."""
        return self.speeds[self.stage]

    def update(self, episodes: float, survived: float) -> bool:
        """Add one iteration's finished and timed-out episodes; True when the ceiling rose."""
        if self.stage == len(self.speeds) - 1:
            return False
        self.window.append((episodes, survived))
        total = sum(e for e, _ in self.window)
        if total < self.cfg.min_episodes:
            return False
        if sum(s for _, s in self.window) / max(total, 1.0) < self.cfg.survival_rate:
            return False
        self.stage += 1
        self.window.clear()
        return True

    def state(self) -> dict:
        """What a resume needs."""
        return {"stage": self.stage, "window": list(self.window)}

    def load_state(self, state: dict) -> None:
        """Restore `state`."""
        self.stage = state["stage"]
        self.window = deque(map(tuple, state["window"]), maxlen=self.cfg.window_iterations)


def teacher_state(teacher) -> dict[str, Tensor] | None:
    """Every tensor attribute of the teacher (its clocks, headings, last command), copied.

    A peer keeps its episode memory in tensor attributes; saving all of them, constants
    included, stays complete when one is added.
    """
    if teacher is None:
        return None
    return {k: v.clone() for k, v in vars(teacher).items() if isinstance(v, Tensor)}


def tightened_limit(limit_m: float, path_error_m: float, cfg) -> float:
    """The path limit after a validation: x factor when the error is under ratio x limit."""
    if not cfg.enabled or path_error_m >= cfg.trigger_ratio * limit_m:
        return limit_m
    return max(cfg.min_m, limit_m * cfg.factor)


def selection_key(row: dict) -> tuple[float, float, float]:
    """Checkpoint selection (docs/expert.md): highest path SR, then lowest path error, MPKPE."""
    return (-row["path_sr"], row["path_error_m"], row["mpkpe_mm"])


class ExpertRunner(Runner):
    """`Runner` for the expert; `validation_env()` builds a fresh validation environment."""

    def __init__(
        self,
        xcfg: ExpertCfg,
        env,
        policy,
        *,
        teacher=None,
        validation_env=None,
        validation_names: list[str] | None = None,
        **kw,
    ) -> None:
        self.xcfg, self.teacher = xcfg, teacher
        self.speed = SpeedCurriculum(xcfg.speed, xcfg.path.speeds)
        self.path_limit_m = xcfg.path.path_limit_m
        env.set_max_speed(self.speed.max_speed)
        env.set_path_limit(self.path_limit_m)
        super().__init__(xcfg.train, env, policy, **kw)
        self.validation_env, self.validation_names = validation_env, validation_names or []
        self.actor = AnchoredActor(policy, teacher, env) if teacher is not None else policy
        self.samples, self.wall_s, self.curve = 0, 0.0, []
        self._clock = time.perf_counter()
        self._last_save = self._clock
        policy.bc_cap = xcfg.anchor.cap
        if xcfg.freeze_log_std:
            policy.log_std.requires_grad_(False)

    # ---- one iteration ---------------------------------------------------------------------
    def collect(self) -> Segment:
        """One segment, the teacher labelling it when the anchor is on."""
        from bwm.train.rollout import collect

        cpu = self.device.type == "cpu"
        threads = (self.cfg.num_threads, self.cfg.rollout_torch_threads) if cpu else None
        seg, self.obs = collect(
            self.env,
            self.actor,
            self.obs,
            self.cfg.ppo.num_steps_per_env,
            self.generator,
            threads,
        )
        _check_finite(
            {k: seg.data[k] for k in ("reward", "state", "window", "privileged")},
            f"rollout of iteration {self.iteration}",
            self.last_good,
        )
        self._threads(self.cfg.num_threads)
        return seg

    def anchor_weight(self) -> float:
        """This iteration's anchor weight (0 during the critic warm-up and without a teacher)."""
        updates = self.iteration - self.cfg.critic_warmup_iterations
        if self.teacher is None or updates < 0:
            return 0.0
        return self.xcfg.anchor.weight(updates)

    def iterate(self) -> dict[str, float]:
        """The base iteration, then the speed curriculum and the expert's counters."""
        self.policy.bc_weight = self.anchor_weight()
        stats = super().iterate()
        seg_steps = self.cfg.ppo.num_steps_per_env * self.env.num_envs
        self.samples += seg_steps
        if self.speed.update(stats.pop("_episodes"), stats.pop("_survived")):
            self.env.set_max_speed(self.speed.max_speed)
        return stats | {
            "expert/samples": float(self.samples),
            "expert/anchor_weight": self.policy.bc_weight,
            "expert/max_speed": self.speed.max_speed,
            "expert/path_limit_m": self.path_limit_m,
        }

    def _rollout_stats(self, seg: Segment) -> dict[str, float]:
        """The base statistics plus the training path error and path terminations."""
        stats = super()._rollout_stats(seg)
        infos = seg.infos
        err = torch.stack([i["path_error_m"] for i in infos])
        done = torch.stack([i["done"] for i in infos])
        failed = torch.stack([i["terminated"] for i in infos])
        path = torch.stack([i["terminations"]["path"] for i in infos])
        counts = torch.stack([err.mean(), done.sum(), failed.sum(), path.sum()]).tolist()
        if "teacher_action" in seg.data:
            d = seg.data
            gap = (d["mean"] - d["teacher_action"]).square().sum(-1).mean()
            stats["expert/teacher_mse"] = float(gap)
        return stats | {
            "expert/train_path_error_m": counts[0],
            "expert/path_terminations": counts[3],
            "_episodes": counts[1],
            "_survived": counts[1] - counts[2],
        }

    # ---- the run ---------------------------------------------------------------------------
    def learn(self, progress=None) -> list[dict[str, float]]:
        """Iterate to `cfg.iterations`, validating and checkpointing as configured."""
        out, every = self.cfg.out_dir, self.xcfg.validation.interval_iterations
        out.mkdir(parents=True, exist_ok=True)
        if self.validation_env is not None and self.iteration == 0 and not self.curve:
            self._validate_and_save(out / "model_000000.pt")  # the start: the student itself
        while self.iteration < self.cfg.iterations:
            stats = self.iterate()
            self.history.append(stats)
            self._log(stats)
            if progress is not None:
                progress(self.iteration, stats)
            path = out / f"model_{self.iteration:06d}.pt"
            if self.validation_env is not None and self.iteration % every == 0:
                self._validate_and_save(path)
            elif (
                self.iteration % self.cfg.save_interval == 0
                or self.iteration == self.cfg.iterations
            ):
                self.save(path)
            elif time.perf_counter() - self._last_save > 60 * self.xcfg.checkpoint_minutes:
                self.save(out / "latest.pt", latest=False)  # timed: only the newest is kept
        return self.history

    def _validate_and_save(self, path: Path) -> None:
        from bwm.train.expert_validate import validate

        assert self.validation_env is not None  # the caller checked
        env = self.validation_env()
        try:
            row = validate(self.policy, env, self.xcfg.validation, self.validation_names)
        finally:
            env.close()
        self.path_limit_m = tightened_limit(
            self.path_limit_m, row["path_error_m"], self.xcfg.path_limit
        )
        self.env.set_path_limit(self.path_limit_m)
        row = {
            "iteration": self.iteration,
            "samples": self.samples,
            "wall_s": self.elapsed_s(),
            "path_limit_m": self.path_limit_m,
            "max_speed": self.speed.max_speed,
            "anchor_weight": self.policy.bc_weight,
        } | row
        best = min(self.curve, key=selection_key, default=None)
        self.curve.append(row)
        self._write_curve()
        if self.writer is not None:
            for k, v in row.items():
                self.writer.add_scalar(f"validation/{k}", v, self.iteration)
        self.save(path)
        if best is None or selection_key(row) < selection_key(best):
            self.save(path.parent / "best.pt", latest=False)

    def elapsed_s(self) -> float:
        """Wall seconds of the run so far, over all its pieces."""
        return self.wall_s + time.perf_counter() - self._clock

    def _log(self, stats: dict[str, float]) -> None:
        line = json.dumps({"iteration": self.iteration, "wall_s": self.elapsed_s()} | stats)
        with open(self.cfg.out_dir / "log.jsonl", "a") as f:
            f.write(line + "\n")
        if self.writer is not None:
            for k, v in stats.items():
                self.writer.add_scalar(k, v, self.iteration)

    def _write_curve(self) -> None:
        out = self.cfg.out_dir
        atomic_write_text(out / "curve.json", json.dumps(self.curve, indent=1) + "\n")
        lines: list[str] = [",".join(CURVE_KEYS)]
        lines += [",".join(f"{row[k]:.6g}" for k in CURVE_KEYS) for row in self.curve]
        atomic_write_text(out / "curve.csv", "\n".join(lines) + "\n")

    # ---- checkpoints -----------------------------------------------------------------------
    def save(self, path: Path, latest: bool = True) -> Path | None:
        """A checkpoint at `path` (and `latest.pt` unless `latest` is False)."""
        from bwm.checkpoint import save_checkpoint

        payload = self.state()
        save_checkpoint(path, payload)
        if latest:
            save_checkpoint(path.parent / "latest.pt", payload)
        self.last_good, self._last_save = path, time.perf_counter()
        return path

    def state(self) -> dict:
        """The base runner's state plus everything of the expert's run."""
        return super().state() | {
            "expert_cfg": self.xcfg,
            "speed_curriculum": self.speed.state(),
            "path_limit_m": self.path_limit_m,
            "samples": self.samples,
            "wall_s": self.elapsed_s(),
            "curve": self.curve,
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": np.random.get_state(),
            "teacher_state": teacher_state(self.teacher),
        }

    def resume(self, path: Path) -> None:
        """Continue the run saved at `path` bit for bit (see `Runner.resume`)."""
        super().resume(path)
        ck = load_checkpoint(path, self.device)
        self.speed.load_state(ck["speed_curriculum"])
        self.path_limit_m = ck["path_limit_m"]
        self.samples, self.wall_s, self.curve = ck["samples"], ck["wall_s"], ck["curve"]
        self._clock = self._last_save = time.perf_counter()
        torch.set_rng_state(ck["torch_rng"])
        np.random.set_state(ck["numpy_rng"])
        if self.teacher is not None and ck["teacher_state"] is not None:
            for k, v in ck["teacher_state"].items():
                setattr(self.teacher, k, v.clone())
        # The environment's state (sampling weights, path limit) came back with `env`.
        log = self.cfg.out_dir / "log.jsonl"
        kept = [json.dumps({"iteration": i + 1} | h) for i, h in enumerate(self.history)]
        atomic_write_text(log, "".join(line + "\n" for line in kept))
        if self.curve:
            self._write_curve()
