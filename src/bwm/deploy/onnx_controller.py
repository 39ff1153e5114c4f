"""The deployed step under ONNX Runtime, for the live loop (`bwm play/serve --runtime onnx`).

`OnnxController` runs the graph `bwm.deploy.export` writes (`bwm.controller.control_step` with
the KV cache and G_{t-1} as explicit tensors) in an onnxruntime session, and holds between
steps what `bwm.controller.Controller` holds: the cache, the mixture G_{t-1}, whether it is
valid, the last action, R_safe. It answers the calls the live loop makes (`step`, `invalidate`,
`r_safe`, `warm_up`) and `reset`, `state`, `load_state` as `Controller` does, so the loop runs
either; its actions equal the torch controller's within float tolerance
(`tests/deploy/test_onnx_controller.py`). The step is one graph, so the loop reports its whole
time under `transformer`, as for a compiled torch step.

A reset is applied to the held state at once, with `KVCache.reset` as the torch controller does
(the graph's own `reset` input is always fed False), so an explicit a_{t-1} after a reset is used
as given, as there.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from bwm.controller import ControllerState, InvalidateReason, Mixture
from bwm.deploy.export import INPUT_NAMES, OUTPUT_NAMES
from bwm.filter import R_SAFE, FilterCfg
from bwm.model.transformer import KVCache

CARRIED = tuple(name for name in INPUT_NAMES if f"new_{name}" in OUTPUT_NAMES)
"""Inputs the graph returns updated (the cache's five tensors, the mixture's three)."""
_CACHE, _MIXTURE = CARRIED[:5], CARRIED[5:]


class OnnxStepResult(NamedTuple):
    """What the live loop reads of a step (the names and shapes of `StepResult`'s fields)."""

    action: Tensor
    """PD targets a_t to apply (the policy mean), (B, A)."""
    fired: Tensor
    """The filter retracted the command, bool (B,); False on pass-through."""
    m2: Tensor
    """M^2_{k*}(z_raw) under G_{t-1}, (B,); 0 on pass-through."""
    passed_through: Tensor
    """No predecessor mixture existed, so no filtering was attempted, bool (B,)."""
    next_state: Tensor
    """The world model's prediction s_hat_{t+1}, (B, state_dim)."""


def _f32(x: Tensor) -> np.ndarray:
    return x.detach().cpu().numpy().astype(np.float32, copy=False)


class OnnxController:
    """The exported step in an onnxruntime session, with the state between steps held here."""

    compiled = True
    """The step is one graph: the loop attaches no stage hooks and times it whole."""

    def __init__(
        self,
        path: str | Path,
        r_safe: float | None = None,
        num_envs: int = 1,
        threads: int = 1,
    ) -> None:
        """Open `path` (written by `export_onnx`); every env starts fresh, as `Controller`'s.

        Args:
            path: The exported step (.onnx).
            r_safe: Initial safety radius (None: the default recorded in the metadata).
            num_envs: Batch size B.
            threads: onnxruntime intra-op threads (1: the one-core deployment budget).

        Raises:
            ValueError: The graph's inputs are not those of the deployed step.
        """
        from bwm.eval.peers.runtime import BatchedOnnx

        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.runtime = BatchedOnnx(Path(path), threads=threads)
        self.metadata: dict = self.runtime.metadata
        """The deployment metadata attached at export (joint order, gains, rate, ...)."""
        if self.runtime.input_names != INPUT_NAMES or self.runtime.output_names != OUTPUT_NAMES:
            raise ValueError(f"{path} is not an exported deployed step (bwm export)")
        shapes = {i.name: i.shape[1:] for i in self.runtime.session.get_inputs()}
        self.num_envs = b = num_envs
        self.window_dim, self.state_dim = shapes["window"][0], shapes["state"][0]
        self.action_dim = shapes["prev_action"][0]
        k = shapes["mix_weights"][0]
        self._state = {
            "cache_k": np.zeros((b, *shapes["cache_k"]), np.float32),
            "cache_v": np.zeros((b, *shapes["cache_v"]), np.float32),
            "cache_valid": np.zeros((b, *shapes["cache_valid"]), bool),
            "cache_pos": np.zeros(b, np.int64),
            "cache_t": np.zeros(b, np.int64),
            "mix_weights": np.full((b, k), 1.0 / k, np.float32),
            "mix_mu": np.zeros((b, *shapes["mix_mu"]), np.float32),
            "mix_log_sigma": np.zeros((b, *shapes["mix_log_sigma"]), np.float32),
        }
        self._has_prev = np.zeros(b, bool)
        self._last_action = torch.zeros(b, self.action_dim)
        self._no_reset = np.zeros(b, bool)
        self.last_invalidation: InvalidateReason | None = None
        self.r_safe = self.metadata.get("r_safe_default", R_SAFE) if r_safe is None else r_safe

    @classmethod
    def from_model(cls, model, r_safe: float | None = None, threads: int = 1) -> OnnxController:
        """Export `model`'s step to a temporary file and open it (the file is removed after).

        Args:
            model: A `BehaviorWorldModel`.
            r_safe: Initial safety radius (None: the filter's default).
            threads: onnxruntime intra-op threads.
        """
        from bwm.deploy.export import export_onnx

        with tempfile.TemporaryDirectory(prefix="bwm-onnx-") as tmp:
            path = export_onnx(model, Path(tmp) / "step.onnx", {"r_safe_default": R_SAFE})
            return cls(path, r_safe, threads=threads)

    def action_gap(self, model) -> float:
        """Largest |action| difference from `model`'s torch step (inf where the sizes differ).

        Two steps of random inputs from a fresh state; the held state is left as it was.

        Args:
            model: The `BehaviorWorldModel` this graph should have been exported from.
        """
        from bwm.controller import Controller

        ref, cfg, b = Controller(model, R_SAFE, self.num_envs), model.cfg, self.num_envs
        sizes = [t.shape for t in (*ref.cache.to_tuple(), *ref.mixture)]
        dims = (cfg.window_dim, cfg.state_dim, cfg.action_dim)
        if sizes != [self._state[n].shape for n in CARRIED] or dims != (
            self.window_dim,
            self.state_dim,
            self.action_dim,
        ):
            return float("inf")
        saved, r_safe, reason = self.state(), self._r_safe, self.last_invalidation
        self.load_state(ref.state())
        self.r_safe = R_SAFE
        gen, gap = torch.Generator().manual_seed(0), 0.0
        for _ in range(2):  # the second filters against the first's mixture
            window = torch.randn(b, cfg.window_dim, generator=gen)
            state = torch.randn(b, cfg.state_dim, generator=gen)
            a_ref = ref.step(window, state).action
            gap = max(gap, float((self.step(window, state).action - a_ref).abs().max()))
        self.load_state(saved)
        self.r_safe, self.last_invalidation = r_safe, reason
        return gap

    # The state, as `Controller` exposes it --------------------------------------------------
    @property
    def r_safe(self) -> float | Tensor:
        """Safety radius read at every step: a float (validated, inf allowed) or one per env."""
        return self._r_safe

    @r_safe.setter
    def r_safe(self, value: float | Tensor) -> None:
        if isinstance(value, Tensor):
            if value.shape != (self.num_envs,):
                raise ValueError(f"per-env r_safe must have shape ({self.num_envs},)")
            self._r_safe: float | Tensor = value.detach().float().cpu().clone()
            self._r_safe_feed = self._r_safe.numpy()
        else:
            FilterCfg(r_safe=float(value))  # the same validation as the torch controller's
            self._r_safe = float(value)
            self._r_safe_feed = np.full(self.num_envs, self._r_safe, np.float32)

    @property
    def cache(self) -> KVCache:
        """The KV cache after the last step (views of the held arrays)."""
        return KVCache(*(torch.from_numpy(self._state[n]) for n in _CACHE))

    @property
    def mixture(self) -> Mixture:
        """G_{t-1} for the next step (the mixture emitted by the last one)."""
        return Mixture(*(torch.from_numpy(self._state[n]) for n in _MIXTURE))

    @property
    def has_mixture(self) -> Tensor:
        """Bool (B,): the next step filters this env (False: it passes through)."""
        return torch.from_numpy(self._has_prev)

    @property
    def last_action(self) -> Tensor:
        """The action returned by the last step, used as a_{t-1} by default, (B, A)."""
        return self._last_action

    def state(self) -> ControllerState:
        """A copy of the state between steps; later steps leave it untouched."""
        return ControllerState(
            self.cache, self.mixture, self.has_mixture, self._last_action
        ).clone()

    def load_state(self, state: ControllerState) -> None:
        """Continue from a state taken by `state()` (either controller's; it is copied)."""
        if state.has_mixture.shape != (self.num_envs,):
            raise ValueError(f"state is for {state.has_mixture.shape[0]} envs, not {self.num_envs}")
        held = (*state.cache.to_tuple(), *state.mixture)
        for name, value in zip(CARRIED, held, strict=True):
            self._state[name] = value.detach().cpu().numpy().astype(self._state[name].dtype)
        self._has_prev = state.has_mixture.cpu().numpy().copy()
        self._last_action = state.last_action.detach().float().cpu().clone()

    def reset(self, env_mask: Tensor) -> None:
        """Temporal reset of the envs in `env_mask`, bool (B,): history, mixture, last action."""
        cache = self.cache.reset(env_mask)
        self._state["cache_valid"] = cache.valid.numpy()
        self._state["cache_pos"] = cache.pos.numpy()
        self._has_prev = self._has_prev & ~env_mask.numpy()
        self._last_action = torch.where(env_mask[:, None], 0.0, self._last_action)

    def invalidate(self, env_mask: Tensor, reason: InvalidateReason) -> None:
        """Discard G_{t-1} for the envs in `env_mask` (bool (B,)); their history is kept."""
        self._has_prev = self._has_prev & ~env_mask.numpy()
        self.last_invalidation = reason

    def warm_up(self) -> None:
        """Run two throwaway steps (the session's first runs allocate), then restore the state."""
        saved, reason = self.state(), self.last_invalidation
        window = torch.zeros(self.num_envs, self.window_dim)
        state = torch.zeros(self.num_envs, self.state_dim)
        for _ in range(2):  # the second with G_{t-1} present, as every later step
            self.step(window, state)
        self.load_state(saved)
        self.last_invalidation = reason

    def step(self, window: Tensor, state: Tensor, *, a_prev: Tensor | None = None):
        """Run one control step for all envs (the policy mean, as `Controller.step`).

        Args:
            window: Reference windows c_t, (B, window_dim).
            state: Proprioception s_t, (B, state_dim).
            a_prev: a_{t-1} when the caller applied something else (PD hand-off); default:
                the action this controller returned last.

        Returns:
            An `OnnxStepResult`; `action` is what to apply.
        """
        a_prev = self._last_action if a_prev is None else a_prev
        feeds = {
            "window": _f32(window),
            "state": _f32(state),
            "prev_action": _f32(a_prev),
            **self._state,
            "has_mixture": self._has_prev,
            "reset": self._no_reset,
            "r_safe": self._r_safe_feed,
        }
        out = dict(zip(OUTPUT_NAMES, self.runtime.run(list(OUTPUT_NAMES), feeds), strict=True))
        passed = ~self._has_prev
        self._state = {name: out[f"new_{name}"] for name in CARRIED}
        self._has_prev = np.ones_like(self._has_prev)
        self._last_action = torch.from_numpy(out["action"])
        return OnnxStepResult(
            action=self._last_action,
            fired=torch.from_numpy(out["fired"]),
            m2=torch.from_numpy(out["m2"]),
            passed_through=torch.from_numpy(passed),
            next_state=torch.from_numpy(out["next_state"]),
        )
