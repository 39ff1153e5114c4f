"""Saving and restoring a `TrackingEnv` mid-run, for a bit-for-bit training resume.

What the constructor rebuilds from the config, the corpus and the seed (the scene, the motion
library, startup randomization, the fallen-pose bank) is not saved; everything that changes as
the environment steps is: every tensor attribute of the env and of its event countdowns, the
sampling weights, the random generator, the fallen curriculum and the simulator's own state.
Saving all tensor attributes, constants included, keeps this complete when a buffer is added.
"""

from __future__ import annotations

import torch


def _tensors(obj) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in vars(obj).items() if isinstance(v, torch.Tensor)}


def env_state(env) -> dict | None:
    """The state of `env`, or None when its simulator cannot save its own."""
    sim_state = getattr(env.sim, "state_dict", None)
    if sim_state is None:
        return None
    return {
        "num_envs": env.num_envs,
        "seed": env._seed,
        "tensors": _tensors(env),
        "events": _tensors(env.events),
        "sampler_weights": env.sampler.weights.clone(),
        "generator": env.gen.get_state(),
        "fallen_max_inclination_rad": env.fallen_max_inclination_rad,
        "sim": sim_state(),
    }


def load_env_state(env, state: dict) -> None:
    """Restore `env_state` into an env built with the same config, corpus, size and seed."""
    built = (env.num_envs, env._seed)
    if (state["num_envs"], state["seed"]) != built:
        raise ValueError(
            f"the checkpoint's environment had {state['num_envs']} envs and seed "
            f"{state['seed']}, this one {built[0]} and {built[1]}: resume with the same "
            "--num-envs and --seed"
        )
    for k, v in state["tensors"].items():
        setattr(env, k, v.clone())
    for k, v in state["events"].items():
        setattr(env.events, k, v.clone())
    env.sampler.weights = state["sampler_weights"].clone()
    env.gen.set_state(state["generator"])
    env.fallen_max_inclination_rad = state["fallen_max_inclination_rad"]
    env.sim.load_state_dict(state["sim"])
