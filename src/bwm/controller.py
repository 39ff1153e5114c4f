"""The deployed control step of paper 3.4: training rollouts, evaluation and the live loop use it.

Strict order: c_t -> E -> z_raw -> filter against G_{t-1} -> z_t -> policy step with the KV cache
-> (a_t, s_hat_{t+1}, G_t); G_t is kept for the next step. Filtering against the mixture of the
current step would leak the command into its own admissibility test. An env passes through
unfiltered when it has no predecessor mixture: the first step after creation, after a temporal
reset, and after any event that discards G_{t-1} (a commanded behaviour switch, a hand-off to or
from direct PD control).

`control_step` is the pure step; `Controller` only holds the state between steps.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import torch
from torch import Tensor

from bwm.filter import FilterCfg, retract
from bwm.model.bwm import BehaviorWorldModel
from bwm.model.heads import BWMOutput
from bwm.model.transformer import KVCache


class Mixture(NamedTuple):
    """A mixture G over the next latent command, leading shape (B,)."""

    weights: Tensor
    """Weights pi_k, (B, K)."""
    mu: Tensor
    """Means, (B, K, D)."""
    log_sigma: Tensor
    """Log sigmas (unclamped, as emitted), (B, K, D)."""


class StepResult(NamedTuple):
    """Everything one control step produces, per env."""

    action: Tensor
    """PD targets a_t to apply: the policy mean, or a sample when asked for, (B, A)."""
    z_raw: Tensor
    """E(c_t), (B, D)."""
    z_filtered: Tensor
    """The command the policy consumed, (B, D)."""
    fired: Tensor
    """The filter retracted the command, bool (B,); False on pass-through."""
    m2: Tensor
    """M^2_{k*}(z_raw) under G_{t-1}, (B,); 0 on pass-through (there is no mixture)."""
    k: Tensor
    """Selected component k*, int64 (B,); meaningless on pass-through."""
    passed_through: Tensor
    """No predecessor mixture existed, so no filtering was attempted, bool (B,)."""
    out: BWMOutput
    """The network's outputs; (out.weights, out.mu, out.log_sigma) is G_t."""


class ControllerState(NamedTuple):
    """Everything a `Controller` carries between steps (for checkpoints and exact resumes)."""

    cache: KVCache
    """KV cache after the last step."""
    mixture: Mixture
    """G_{t-1} for the next step."""
    has_mixture: Tensor
    """Bool (B,): the next step filters this env."""
    last_action: Tensor
    """Default a_{t-1} for the next step, (B, A)."""

    def clone(self) -> ControllerState:
        """A copy that shares no storage with this state."""
        return ControllerState(
            self.cache.clone(),
            Mixture(*(m.clone() for m in self.mixture)),
            self.has_mixture.clone(),
            self.last_action.clone(),
        )


class InvalidateReason(enum.Enum):
    """Events that discard G_{t-1} without a temporal reset (paper 3.4)."""

    BEHAVIOUR_SWITCH = "behaviour_switch"
    """The command source switched to another behaviour."""
    PD_HANDOFF = "pd_handoff"
    """Control passed to or from direct PD control."""


def control_step(
    model: BehaviorWorldModel,
    window: Tensor,
    state: Tensor,
    a_prev: Tensor,
    cache: KVCache,
    prev: Mixture,
    has_prev: Tensor,
    r_safe: float | Tensor,
    filter_cfg: FilterCfg,
) -> tuple[StepResult, KVCache]:
    """One deployed step for a batch of envs (deterministic action: the policy mean).

    Args:
        model: The network.
        window: Reference windows c_t, (B, window_dim).
        state: Proprioception s_t, (B, state_dim).
        a_prev: Previous actions a_{t-1}, (B, action_dim).
        cache: KV cache after the previous step (already reset where episodes restart).
        prev: G_{t-1}, the mixture emitted by the previous step.
        has_prev: Bool (B,): `prev` is valid for this env; False passes the env through.
        r_safe: Safety radius, float or (B,).
        filter_cfg: Supplies the log sigma clamp.

    Returns:
        (result, cache): the step's outputs and the cache including this step.
    """
    z_raw = model.encode(window)
    f = retract(
        z_raw,
        prev.weights,
        prev.mu,
        prev.log_sigma,
        r_safe,
        log_sigma_min=filter_cfg.log_sigma_min,
        log_sigma_max=filter_cfg.log_sigma_max,
    )
    z = torch.where(has_prev[:, None], f.z, z_raw)
    out, cache = model.step(state, a_prev, z, cache)
    result = StepResult(
        action=out.action_mean,
        z_raw=z_raw,
        z_filtered=z,
        fired=f.fired & has_prev,
        m2=torch.where(has_prev, f.m2, 0.0),
        k=f.k,
        passed_through=~has_prev,
        out=out,
    )
    return result, cache


def _same_device(asked: torch.device, actual: torch.device) -> bool:
    # "cuda" names whichever CUDA device is current; the model's parameters say "cuda:0".
    return asked.type == actual.type and asked.index in (None, actual.index)


class Controller:
    """Holds the state between deployed steps: KV cache, G_{t-1}, last action, R_safe."""

    def __init__(
        self,
        model: BehaviorWorldModel,
        filter_cfg: FilterCfg | float | None = None,
        num_envs: int = 1,
        device: torch.device | str | None = None,
        compile: bool = False,
    ) -> None:
        """Start every env fresh: empty cache, no predecessor mixture, zero last action.

        Args:
            model: The network; its parameters fix the device and dtype.
            filter_cfg: Filter settings, or just R_safe as a float (None: the defaults).
            num_envs: Batch size B.
            device: Must match the model's device when given.
            compile: Run the step through torch.compile (inductor), for deployment: one robot's
                step is about 25% faster on a CPU; the first step compiles (20-45 s on a CPU,
                cached on disk for later runs). R_safe is then held as a tensor, so changing
                it at runtime does not recompile.
        """
        if not isinstance(filter_cfg, FilterCfg):
            filter_cfg = FilterCfg() if filter_cfg is None else FilterCfg(r_safe=float(filter_cfg))
        param = model.heads.action_log_std
        if device is not None and not _same_device(torch.device(device), param.device):
            raise ValueError(f"Controller device {device} differs from the model's {param.device}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.model, self.filter_cfg, self.num_envs = model, filter_cfg, num_envs
        self.device, self.dtype = param.device, param.dtype
        self.compiled = compile
        self._step_fn = torch.compile(control_step, dynamic=False) if compile else control_step
        self.last_invalidation: InvalidateReason | None = None
        self.r_safe = filter_cfg.r_safe
        cfg = model.cfg
        k, d = cfg.num_mixtures, cfg.latent_dim
        dev, dt = self.device, self.dtype
        self._cache = model.empty_cache(num_envs)
        self._prev = Mixture(
            torch.full((num_envs, k), 1.0 / k, device=dev, dtype=dt),
            torch.zeros(num_envs, k, d, device=dev, dtype=dt),
            torch.zeros(num_envs, k, d, device=dev, dtype=dt),
        )
        self._has_prev = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        self._last_action = torch.zeros(num_envs, cfg.action_dim, device=dev, dtype=dt)

    @property
    def r_safe(self) -> float | Tensor:
        """Safety radius read at every step: a float, or one per env (B,).

        A float is validated (>= 0, inf allowed); a tensor's values are not, as that would cost a
        host synchronisation (a NaN radius never fires, a negative one acts as its magnitude).
        """
        return self._r_safe

    @r_safe.setter
    def r_safe(self, value: float | Tensor) -> None:
        if isinstance(value, Tensor):
            if value.shape != (self.num_envs,):
                raise ValueError(f"per-env r_safe must have shape ({self.num_envs},)")
            self._r_safe: float | Tensor = value.to(device=self.device, dtype=self.dtype)
            self._r_safe_arg = self._r_safe
        else:
            FilterCfg(r_safe=float(value))  # the same validation as the config
            self._r_safe = self._r_safe_arg = float(value)
            if self.compiled:  # a float would be a compile-time constant: one graph per value
                self._r_safe_arg = torch.full(
                    (self.num_envs,), float(value), device=self.device, dtype=self.dtype
                )

    @property
    def cache(self) -> KVCache:
        """The KV cache after the last step; `.clone()` it to keep it as a segment prefix.

        The next step updates its buffers in place.
        """
        return self._cache

    @property
    def mixture(self) -> Mixture:
        """G_{t-1} for the next step (the mixture emitted by the last one)."""
        return self._prev

    @property
    def has_mixture(self) -> Tensor:
        """Bool (B,): the next step filters this env (False: it passes through)."""
        return self._has_prev

    @property
    def last_action(self) -> Tensor:
        """The action returned by the last step, used as a_{t-1} by default, (B, A)."""
        return self._last_action

    def state(self) -> ControllerState:
        """A copy of the state between steps; later steps leave it untouched."""
        return ControllerState(self._cache, self._prev, self._has_prev, self._last_action).clone()

    def load_state(self, state: ControllerState) -> None:
        """Continue from a state taken by `state()` (it is copied, so it can be loaded again)."""
        if state.has_mixture.shape != (self.num_envs,):
            raise ValueError(f"state is for {state.has_mixture.shape[0]} envs, not {self.num_envs}")
        self._cache, self._prev, self._has_prev, self._last_action = state.clone()

    def reset(self, env_mask: Tensor) -> None:
        """Temporal reset of the envs in `env_mask`, bool (B,): history, mixture, last action."""
        self._cache = self._cache.reset(env_mask)
        self._has_prev = self._has_prev & ~env_mask
        self._last_action = torch.where(env_mask[:, None], 0.0, self._last_action)

    def invalidate(self, env_mask: Tensor, reason: InvalidateReason) -> None:
        """Discard G_{t-1} for the envs in `env_mask` (bool (B,)); their history is kept."""
        self._has_prev = self._has_prev & ~env_mask
        self.last_invalidation = reason

    def warm_up(self) -> None:
        """Run two throwaway steps, then restore the state exactly.

        A compiled step compiles here rather than in the first control period; an eager
        controller only warms its allocator.
        """
        saved, reason = self.state(), self.last_invalidation
        cfg = self.model.cfg
        window = torch.zeros(self.num_envs, cfg.window_dim, device=self.device, dtype=self.dtype)
        state = torch.zeros(self.num_envs, cfg.state_dim, device=self.device, dtype=self.dtype)
        for _ in range(2):  # the second with G_{t-1} present, as every later step
            self.step(window, state)
        self.load_state(saved)
        self.last_invalidation = reason

    @torch.no_grad()
    def step(
        self,
        window: Tensor,
        state: Tensor,
        *,
        a_prev: Tensor | None = None,
        sample: bool = False,
        generator: torch.Generator | None = None,
    ) -> StepResult:
        """Run one control step for all envs.

        No gradients are recorded. This is no_grad rather than inference_mode so that clones of
        the cache can serve as training prefixes; a caller may still wrap it in inference_mode
        for deployment, as long as it does so from the first step on.

        Args:
            window: Reference windows c_t, (B, window_dim).
            state: Proprioception s_t, (B, state_dim).
            a_prev: a_{t-1} when the caller applied something else (clipped, PD hand-off);
                default: the action this controller returned last.
            sample: Draw the action from the Gaussian policy (training rollouts) instead of
                taking its mean (deployment).
            generator: Random generator for the sample.

        Returns:
            The step's result; `action` is what to apply.
        """
        a_prev = self._last_action if a_prev is None else a_prev
        result, self._cache = self._step_fn(
            self.model,
            window,
            state,
            a_prev,
            self._cache,
            self._prev,
            self._has_prev,
            self._r_safe_arg,
            self.filter_cfg,
        )
        if sample:
            out = result.out
            noise = torch.randn(
                out.action_mean.shape, generator=generator, device=self.device, dtype=self.dtype
            )
            result = result._replace(action=out.action_mean + out.action_log_std.exp() * noise)
        self._prev = Mixture(result.out.weights, result.out.mu, result.out.log_sigma)
        self._has_prev = torch.ones_like(self._has_prev)
        self._last_action = result.action
        return result
