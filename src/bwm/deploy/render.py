"""Offscreen video (MP4) of a rollout with the reference drawn as a translucent ghost.

MuJoCo's `Renderer` needs an OpenGL context without a display: EGL first, then OSMesa. MuJoCo
reads `MUJOCO_GL` once, when it is first imported (by `bwm.sim`, long before a video is asked
for), so `select_gl_backend` picks the headless context class itself when the variable was not
set to one. Without either backend, `RenderError` says what to install. Frames are recorded
during the loop as qpos only (`QposRecorder`), so the real-time loop never waits on rendering;
the video is rendered afterwards.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bwm.atomic import atomic_write
from bwm.deploy.loop import Snapshot

GL_BACKENDS = ("egl", "osmesa")
"""Headless OpenGL backends tried in order."""


class RenderError(RuntimeError):
    """Offscreen rendering is not possible here; the message names the fix."""


@dataclass(frozen=True, kw_only=True)
class RenderCfg:
    """Video settings."""

    width_px: int = 640
    """Frame width."""
    height_px: int = 480
    """Frame height."""
    fps: float = 50.0
    """Video frame rate (the control rate plays in real time)."""
    ghost_rgba: tuple[float, float, float, float] = (0.3, 0.6, 1.0, 0.35)
    """Colour of the reference ghost."""
    camera_distance_m: float = 3.5
    """Tracking camera distance from the robot's pelvis."""
    camera_elevation_deg: float = -20.0
    """Tracking camera elevation."""
    camera_azimuth_deg: float = 135.0
    """Tracking camera azimuth."""


class QposRecorder:
    """A loop observer keeping the robot's and the reference's qpos of every step."""

    def __init__(self) -> None:
        """Start empty."""
        self.robot: list[np.ndarray] = []
        self.ref: list[np.ndarray] = []

    def __call__(self, snap: Snapshot) -> None:
        """Record one step (the ghost repeats the robot's pose before any frame arrived)."""
        self.robot.append(snap.robot_qpos)
        self.ref.append(snap.robot_qpos if snap.ref_qpos is None else snap.ref_qpos)


def select_gl_backend() -> str:
    """Make MuJoCo's renderer use a headless context (EGL, else OSMesa); returns its name.

    Raises:
        RenderError: When neither can be loaded.
    """
    import importlib

    from mujoco.rendering.classic import gl_context

    asked = os.environ.get("MUJOCO_GL", "").lower()
    if asked in GL_BACKENDS:
        return asked
    errors = []
    for name in GL_BACKENDS:
        if os.environ.get("PYOPENGL_PLATFORM", name) != name:
            continue  # PyOpenGL is already bound to another platform in this process.
        try:
            module = importlib.import_module(f"mujoco.{name}")
            module.GLContext(16, 16).free()
        except Exception as exc:
            errors.append(f"{name}: {exc}")
            continue
        gl_context.GLContext = module.GLContext
        os.environ["MUJOCO_GL"] = name
        return name
    raise RenderError(
        f"no headless OpenGL ({'; '.join(errors) or 'PYOPENGL_PLATFORM is set elsewhere'}); "
        "install EGL (libegl1 and Mesa or a GPU driver) or OSMesa (apt-get install libosmesa6), "
        "or set MUJOCO_GL=egl / MUJOCO_GL=osmesa before starting"
    )


def _renderer(model, cfg: RenderCfg):
    import mujoco

    select_gl_backend()
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, cfg.width_px)
    model.vis.global_.offheight = max(model.vis.global_.offheight, cfg.height_px)
    try:
        return mujoco.Renderer(model, cfg.height_px, cfg.width_px)
    except Exception as exc:
        raise RenderError(
            f"no offscreen OpenGL context with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({exc}); "
            "install EGL (libegl1, a GPU driver or Mesa) or OSMesa (apt-get install libosmesa6) "
            "and set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        ) from None


def _scene_option():
    import mujoco

    opt = mujoco.MjvOption()
    # The scene keeps only collision primitives (group 3), hidden by MuJoCo's default groups.
    opt.geomgroup[:] = 1
    return opt


def _add_ghost(renderer, model, ghost_data, opt, rgba) -> None:
    import mujoco

    scene = renderer.scene
    first = scene.ngeom
    pert = mujoco.MjvPerturb()
    mujoco.mjv_addGeoms(model, ghost_data, opt, pert, mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
    for i in range(first, scene.ngeom):
        scene.geoms[i].rgba[:] = rgba


def render_rollout(
    model,
    robot_qpos: np.ndarray,
    ref_qpos: np.ndarray,
    out_path: str | Path,
    cfg: RenderCfg | None = None,
    mocap: tuple[np.ndarray, np.ndarray] | None = None,
    still_path: str | Path | None = None,
) -> Path:
    """Render a rollout to MP4: the robot, and the reference as a ghost.

    Args:
        model: The scene's MjModel (`plant.sim.models[0]` carries the terrain slot sizes).
        robot_qpos: (T, nq).
        ref_qpos: (T, nq).
        out_path: The .mp4 to write (written to a temporary name, then renamed).
        cfg: Video settings.
        mocap: Terrain slot poses (mocap_pos, mocap_quat) to show, e.g. the plant's data's.
        still_path: Also write the middle frame as a PNG here (for a page or a report).

    Raises:
        RenderError: Without an offscreen OpenGL context.
    """
    import imageio.v2 as imageio
    import mujoco

    cfg, out_path = cfg or RenderCfg(), Path(out_path)
    renderer = _renderer(model, cfg)
    data, ghost = mujoco.MjData(model), mujoco.MjData(model)
    if mocap is not None:
        data.mocap_pos[:], data.mocap_quat[:] = mocap
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation = cfg.camera_distance_m, cfg.camera_elevation_deg
    cam.azimuth = cfg.camera_azimuth_deg
    opt = _scene_option()
    tmp = out_path.with_name(f".{out_path.stem}.tmp.mp4")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        middle = len(robot_qpos) // 2
        with imageio.get_writer(tmp, fps=cfg.fps, macro_block_size=1) as writer:
            for i, (q, qr) in enumerate(zip(robot_qpos, ref_qpos, strict=True)):
                data.qpos[:], ghost.qpos[:] = q, qr
                mujoco.mj_forward(model, data)
                mujoco.mj_kinematics(model, ghost)
                cam.lookat[:] = q[:3]
                renderer.update_scene(data, cam, scene_option=opt)
                _add_ghost(renderer, model, ghost, opt, cfg.ghost_rgba)
                frame = renderer.render()
                writer.append_data(frame)
                if still_path is not None and i == middle:
                    atomic_write(still_path, lambda p, f=frame: imageio.imwrite(p, f, format="png"))
        os.replace(tmp, out_path)
    finally:
        renderer.close()
        if tmp.exists():
            tmp.unlink()
    return out_path
