"""Simulation: one scene, one narrow `Sim` protocol, two backends (MuJoCo C and MuJoCo Warp).

`make_sim` is the only entry point the environment uses; backends import MuJoCo (and Warp)
lazily so that choosing `mujoco` never loads Warp.
"""

from __future__ import annotations

from bwm.sim.protocol import MODEL_FIELDS, SceneInfo, Sim

__all__ = ["MODEL_FIELDS", "SceneInfo", "Sim", "make_sim"]


def make_sim(
    robot,
    num_envs: int,
    *,
    backend: str = "mujoco",
    device: str = "cpu",
    num_threads: int = 2,
    scene_cfg=None,
    scene=None,
) -> Sim:
    """Build the scene of `robot` and a `Sim` of `num_envs` worlds on `backend`.

    Args:
        robot: The embodiment (`bwm.robots.Robot`).
        num_envs: Number of worlds.
        backend: "mujoco" (MuJoCo C, CPU threads) or "warp" (MuJoCo Warp).
        device: Torch device of the state tensors ("cpu", "cuda:0").
        num_threads: Worker threads of the mujoco backend.
        scene_cfg: `bwm.sim.scene.SceneCfg`; defaults when None.
        scene: An already compiled `bwm.sim.scene.SceneModel` (then `scene_cfg` is unused).

    Raises:
        ValueError: On an unknown backend, or torque actuation or an action latency on warp.
    """
    from bwm.sim.scene import SceneCfg, SceneModel

    scene = scene or SceneModel.build(robot, scene_cfg or SceneCfg())
    if backend == "mujoco":
        from bwm.sim.mujoco_backend import MujocoSim

        return MujocoSim(scene, num_envs, num_threads=num_threads, device=device)
    if backend == "warp":
        if scene.cfg.actuation != "position":
            raise ValueError(
                f"the warp backend runs position actuators only; physics profile "
                f"{scene.cfg.profile!r} asks for {scene.cfg.actuation!r} actuation: use "
                "backend 'mujoco' (evaluation does) or the training profile"
            )
        if scene.cfg.action_latency_s:
            raise ValueError(
                f"the warp backend has no action latency; physics profile "
                f"{scene.cfg.profile!r} asks for {scene.cfg.action_latency_s} s: use "
                "backend 'mujoco' (evaluation does) or the training profile"
            )
        from bwm.sim.warp_backend import WarpSim

        return WarpSim(scene, num_envs, device=device)
    raise ValueError(f"unknown sim backend {backend!r}; use 'mujoco' or 'warp'")
