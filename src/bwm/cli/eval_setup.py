"""What `bwm eval` builds above the evaluation layer: environments, policies, fallen banks.

`bwm.eval` never imports the environment or the training stack; this module does, and hands
evaluation picklable factories (`functools.partial` of the functions here) so each worker
process builds its own environment and policy.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from functools import partial

import numpy as np

from bwm.checkpoint import load_network, resolve_checkpoint
from bwm.errors import BwmInputError
from bwm.eval.peers import get_peer, is_peer_name
from bwm.eval.policy import HOLD, PeerActor, load_eval_policy
from bwm.motion.corpus import Corpus
from bwm.run_config import TrainedSetup, from_plain, trained_setup
from bwm.sim.scene import PHYSICS_PROFILES, SceneCfg, on_profile, training_physics

EVAL_BANK_STREAM = 1
"""Random stream of evaluation's fallen-pose bank (training's is 0)."""


def physics(name: str) -> SceneCfg:
    """A named physics profile, or one clear error."""
    if name not in PHYSICS_PROFILES:
        raise BwmInputError(
            None, f"unknown physics profile {name!r}", f"choose from {', '.join(PHYSICS_PROFILES)}"
        )
    return PHYSICS_PROFILES[name]()


def eval_env_cfg(scene: SceneCfg, observations=None):
    """The evaluation environment config on physics `scene`, fallen poses off training's stream.

    `observations` is the policy's `ObservationCfg` (default: the default one); everything else
    is evaluation's own, the same for every policy (the Fall bank above all).
    """
    from bwm.env.config import EnvCfg, eval_cfg

    cfg = eval_cfg(EnvCfg() if observations is None else EnvCfg(observations=observations))
    return replace(
        cfg,
        scene=scene,
        num_threads=1,
        fallen=replace(cfg.fallen, bank_stream=EVAL_BANK_STREAM),
    )


def make_env(env_cfg, seed: int, corpus: Corpus, num_envs: int, robot: str = "g1"):
    """A `TrackingEnv` on `corpus` (the `EnvFactory` evaluation calls in each worker)."""
    from bwm.env.env import TrackingEnv

    return TrackingEnv(env_cfg, corpus, num_envs, seed=seed, robot=robot)


def env_factory(scene: SceneCfg, seed: int):
    """A picklable (corpus, num_envs) -> environment."""
    return partial(make_env, eval_env_cfg(scene), seed)


def policy_env_factory(spec: str, profile: str, seed: int):
    """The environment policy `spec` is evaluated in under physics `profile`, and its scene.

    A checkpoint's stored run configuration (`bwm.run_config.trained_setup`, plain data) gives
    the robot, the scene and the reference window it trained with; `hold` and the peer trackers
    have none and get the defaults. The profile goes on top (`bwm.sim.scene.on_profile`):
    "eval" replaces the physics and keeps the trained control period and box slots,
    "training" is the trained scene itself.

    Returns:
        A picklable (corpus, num_envs) -> environment, and the `SceneCfg` it simulates.
    """
    from bwm.env.config import ObservationCfg

    setup = TrainedSetup() if is_peer(spec) else trained_setup(spec)
    try:
        scene = on_profile(setup.scene, profile)
        obs = from_plain(ObservationCfg, setup.env.get("observations") or {})
    except ValueError as exc:
        raise BwmInputError(spec, str(exc), "evaluate it under --physics training") from None
    return partial(make_env, eval_env_cfg(scene, obs), seed, robot=setup.robot), scene


def is_peer(spec: str) -> bool:
    """Whether `spec` names a built-in or peer policy (`hold`, `holosoma-wbt`, ...)."""
    return is_peer_name(spec)


def make_policy(spec: str, r_safe: float, num_envs: int):
    """`hold`, a peer by name, or a checkpoint by path (the `ActorFactory` of a worker)."""
    if is_peer(spec):
        return PeerActor(get_peer(spec, num_envs))
    return load_eval_policy(spec, num_envs, r_safe)


def policy_factory(spec: str, r_safe: float):
    """A picklable num_envs -> policy.

    A bad policy is refused here, in one clear error, before any worker starts: an unknown name,
    or a checkpoint `bwm.checkpoint.load_network` cannot read.
    """
    if not is_peer(spec):
        if not resolve_checkpoint(spec).is_file():  # `pretrained` names the shipped one
            raise BwmInputError(
                spec,
                "neither `hold`, a peer tracker nor a checkpoint file",
                "give `hold`, a peer name (after `bwm data peers`) or a `bwm train` checkpoint",
            )
        load_network(spec)
    return partial(make_policy, spec, r_safe)


def trained_in(spec: str) -> dict | None:
    """Physics profile and simulator a checkpoint trained in (None for `hold`).

    Training builds its environment from `EnvCfg()` (the training profile) unless the run's
    config carries its own environment config.
    """
    if spec == HOLD:
        return None
    if is_peer(spec):
        return {"physics": "the peer's own (not bwm's MuJoCo)", "simulator": "not MuJoCo C"}
    from bwm.checkpoint import load_checkpoint

    cfg = load_checkpoint(spec)["train_cfg"]
    env = getattr(cfg, "env", None)
    scene = env.scene if env is not None else training_physics()
    return {"physics": asdict(scene), "simulator": cfg.sim}


def same_physics(a: dict | str, b: SceneCfg) -> bool:
    """Whether a recorded physics (a `SceneCfg` dict) equals `b`, names aside."""
    if not isinstance(a, dict):
        return False
    other = asdict(b)
    return {k: v for k, v in a.items() if k != "profile"} == {
        k: v for k, v in other.items() if k != "profile"
    }


def fall_banks(eval_scene: SceneCfg, seed: int, train_seed: int) -> dict:
    """Build evaluation's and training's fallen banks and assert they share no pose.

    Returns what `splits.json` records about the Fall bank.
    """
    from bwm.env.config import FallenCfg
    from bwm.env.fallen import FallenBank
    from bwm.robots import get_robot
    from bwm.sim.scene import SceneModel

    robot = get_robot("g1")
    ours = FallenBank.build(
        SceneModel.build(robot, eval_scene), FallenCfg(bank_stream=EVAL_BANK_STREAM), seed
    )
    theirs = FallenBank.build(SceneModel.build(robot, training_physics()), FallenCfg(), train_seed)
    shared = shared_poses(ours.qpos.numpy(), theirs.qpos.numpy())
    if shared:
        raise AssertionError(f"evaluation's fallen bank shares {shared} poses with training's")
    return {
        "bank_seed": seed,
        "bank_stream": EVAL_BANK_STREAM,
        "bank_size": len(ours.qpos),
        "train_seed": train_seed,
        "train_bank_stream": 0,
        "shared_poses": 0,
        "physics": eval_scene.profile,
    }


def shared_poses(a: np.ndarray, b: np.ndarray, atol: float = 1e-4) -> int:
    """Rows of qpos `a` (M, nq) equal, within `atol` everywhere, to some row of `b` (N, nq).

    The root's xy is left out: banks park every pose at the origin.
    """
    diff = np.abs(a[:, None, 2:] - b[None, :, 2:]).max(-1)
    return int((diff <= atol).any(1).sum())
