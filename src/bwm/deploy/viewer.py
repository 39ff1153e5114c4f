"""A web viewer of the live loop (viser): robot, reference ghost, terrain, filter, R_safe, timings.

The viewer never touches the control thread's state: a daemon thread reads the loop's latest
`Snapshot` at `update_hz`, poses the robot and the ghost by forward kinematics on its own MjData
of the robot's visual model, and pushes transforms and plots to the browser. The R_safe slider
calls `LiveLoop.request_r_safe`, which takes effect at the next control step.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from bwm.deploy.loop import LiveLoop, LoopMode
from bwm.deploy.timing import STAGES, percentiles_ms

ROBOT_RGB = (235, 120, 40)
"""Robot colour (a distinctive orange, which the headless-browser test looks for)."""
GHOST_RGB = (70, 160, 255)
"""Reference ghost colour."""
BOX_RGB = (150, 125, 100)
"""Terrain box colour."""
HUMAN_RGB = (200, 40, 60)
"""Colour of the human stick figure (a `human_frame` stream)."""


@dataclass(frozen=True, kw_only=True)
class ViewerCfg:
    """Settings of the web viewer."""

    host: str = "127.0.0.1"
    """Address to serve on (loopback by default)."""
    port: int = 8080
    """HTTP and WebSocket port of the page."""
    update_hz: float = 20.0
    """Scene updates per second (the control loop runs at its own rate regardless)."""
    plot_window_s: float = 10.0
    """Seconds of M^2 and filter firing shown in the plot."""
    plot_hz: float = 5.0
    """Plot and timing-table refreshes per second."""
    r_safe_max: float = 10.0
    """Upper end of the R_safe slider (the inf setting is available by network message)."""
    ghost_opacity: float = 0.35
    """Opacity of the reference ghost."""
    human_offset_m: tuple[float, float, float] = (0.0, 1.0, 0.0)
    """Where the human stick figure is drawn relative to where the robot copies it (beside)."""
    mesh_cell_m: float = 0.01
    """Grid of the mesh decimation (the G1's meshes have ~400k triangles, too many to draw
    twice in a browser without a GPU); 0 keeps them whole."""


def _mesh_geoms(model: mujoco.MjModel) -> list[int]:
    return [i for i in range(model.ngeom) if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH]


def cluster_mesh(verts: np.ndarray, faces: np.ndarray, cell_m: float):
    """Vertex-clustering decimation: merge vertices per `cell_m` grid cell, drop flat faces."""
    keys = np.floor(verts / cell_m).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    f = inverse.reshape(-1)[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return verts[first], f[keep]


def _mesh_arrays(model: mujoco.MjModel, geom: int, cell_m: float):
    mesh = model.geom_dataid[geom]
    va, vn = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    fa, fn = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    verts, faces = model.mesh_vert[va : va + vn], model.mesh_face[fa : fa + fn]
    return cluster_mesh(verts, faces, cell_m) if cell_m > 0 else (verts.copy(), faces.copy())


def _geom_poses(model, data, geoms: list[int]) -> tuple[np.ndarray, np.ndarray]:
    quat = np.zeros((len(geoms), 4))
    for row, g in enumerate(geoms):
        mujoco.mju_mat2Quat(quat[row], data.geom_xmat[g])
    return data.geom_xpos[geoms].copy(), quat


class LiveViewer:
    """Serves the viewer page for a running `LiveLoop` (call `start`, then `close`)."""

    def __init__(self, loop: LiveLoop, cfg: ViewerCfg | None = None) -> None:
        """Build the scene and the controls; nothing is served until `start`."""
        import viser

        from bwm.robots.model import build_spec

        self.loop, self.cfg = loop, cfg or ViewerCfg()
        self.model = build_spec(loop.plant.robot, visual_meshes=True).compile()
        self._robot_data = mujoco.MjData(self.model)
        self._ghost_data = mujoco.MjData(self.model)
        self.server = viser.ViserServer(host=self.cfg.host, port=self.cfg.port, verbose=False)
        self._add_lights()
        self._geoms = _mesh_geoms(self.model)
        self.robot = self._add_body("/robot", ROBOT_RGB, None)
        self.ghost = self._add_body("/ghost", GHOST_RGB, self.cfg.ghost_opacity)
        self._add_terrain()
        self.human = self._add_human()
        self._add_gui()
        self._aim_camera()
        n = round(self.cfg.plot_window_s * self.cfg.update_hz)
        self._history: collections.deque = collections.deque(maxlen=n)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def url(self) -> str:
        """The page's address."""
        return f"http://{self.cfg.host}:{self.server.get_port()}"

    def _add_body(self, root: str, rgb, opacity: float | None) -> list:
        handles = []
        for g in self._geoms:
            verts, faces = _mesh_arrays(self.model, g, self.cfg.mesh_cell_m)
            handles.append(
                self.server.scene.add_mesh_simple(
                    f"{root}/geom_{g}", verts, faces, color=rgb, opacity=opacity, cast_shadow=False
                )
            )
        return handles

    def _add_human(self):
        """A stick figure for sources that retarget a human (they have `latest_human_w`)."""
        if not hasattr(self.loop.source, "latest_human_w"):
            return None
        from bwm.retarget.skeleton import BONES

        return self.server.scene.add_line_segments(
            "/human",
            np.zeros((len(BONES), 2, 3)),
            HUMAN_RGB,
            thickness=0.02,
            position=self.cfg.human_offset_m,
        )

    def _pose_human(self) -> None:
        kp = getattr(self.loop.source, "latest_human_w", None)  # human sources only
        if kp is not None:
            from bwm.retarget.skeleton import bone_segments

            self.human.points = bone_segments(kp).astype(np.float32)

    def _add_terrain(self) -> None:
        terrain = self.loop.plant.terrain
        for i, box in enumerate(terrain.boxes if terrain is not None else ()):
            c, q, h = (np.asarray(a) for a in (box.center, box.quat, box.half_extents))
            self.server.scene.add_box(
                f"/terrain/box_{i}", color=BOX_RGB, dimensions=2 * h, wxyz=q, position=c
            )

    def _add_lights(self) -> None:
        scene = self.server.scene
        # No HDRI: the default environment map is downloaded, which a robot's LAN may not allow.
        scene.configure_environment_map(hdri=None)
        scene.add_light_ambient("/light/ambient", intensity=0.6)
        scene.add_light_directional("/light/sun", intensity=2.0, wxyz=(0.88, 0.27, 0.36, 0.0))
        scene.add_grid("/floor", width=20.0, height=20.0, cell_size=0.5)

    def _aim_camera(self) -> None:
        root = self.loop.plant.qpos[:3]
        self.server.initial_camera.look_at = tuple(root)
        self.server.initial_camera.position = tuple(root + np.array([2.0, -2.5, 0.8]))

    def _add_gui(self) -> None:
        gui, cfg = self.server.gui, self.cfg
        r0 = float(self.loop.controller.r_safe)
        self.slider = gui.add_slider(
            "R_safe", min=0.0, max=cfg.r_safe_max, step=0.1, initial_value=min(r0, cfg.r_safe_max)
        )
        self.slider.on_update(lambda _event: self.set_r_safe(float(self.slider.value)))
        self.status = gui.add_markdown("**mode** idle")
        x = np.zeros(1)
        self.plot = gui.add_uplot(
            data=(x, x, x),
            series=(
                {"label": "t (s)"},
                {"label": "M^2", "stroke": "blue", "width": 2},
                {"label": "fired", "stroke": "red", "width": 2},
            ),
            title="filter: M^2 under G_{t-1}, fired",
            scales={"x": {"time": False}},
            aspect=1.6,
        )
        self.timings = gui.add_markdown("stage timings: waiting")

    def set_r_safe(self, value: float) -> None:
        """What the slider does: request R_safe for the next control step."""
        self.loop.request_r_safe(value)

    def start(self) -> LiveViewer:
        """Start pushing updates."""
        self._thread.start()
        return self

    def _run(self) -> None:
        period, last_plot = 1.0 / self.cfg.update_hz, 0.0
        while not self._stop.is_set():
            snap = self.loop.latest
            if snap is not None:
                self._update_scene(snap)
                self._history.append((snap.time_s, snap.m2, float(snap.fired)))
                if time.monotonic() - last_plot > 1.0 / self.cfg.plot_hz:
                    last_plot = time.monotonic()
                    self._update_panels(snap)
            self._stop.wait(period)

    def _pose(self, data, qpos, handles: list) -> None:
        data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, data)
        pos, quat = _geom_poses(self.model, data, self._geoms)
        for h, p, q in zip(handles, pos, quat, strict=True):
            h.position, h.wxyz = p, q

    def _update_scene(self, snap) -> None:
        with self.server.atomic():
            self._pose(self._robot_data, snap.robot_qpos, self.robot)
            if snap.ref_qpos is not None:
                self._pose(self._ghost_data, snap.ref_qpos, self.ghost)
            if self.human is not None:
                self._pose_human()

    def _update_panels(self, snap) -> None:
        t, m2, fired = (np.asarray(c) for c in zip(*self._history, strict=True))
        self.plot.data = (t, m2, fired * max(float(m2.max()), 1.0))
        mode = LoopMode(snap.mode).name.lower()
        self.status.content = (
            f"**mode** {mode} · step {snap.step} · R_safe {snap.r_safe:.2f} · "
            f"fired {snap.fired} · overruns {snap.overruns} · rejected {snap.rejected}"
        )
        self.timings.content = self._timing_markdown()

    def _timing_markdown(self) -> str:
        log = self.loop.log
        rows = log.last(round(self.cfg.plot_window_s * self.loop.cfg.control_hz))
        running = log.mode[rows] == LoopMode.RUNNING
        stage = log.stage_s[rows][running]
        lines = ["| stage | p50 ms | p99 ms |", "|---|---|---|"]
        for i, name in enumerate(STAGES):
            p50, p99 = percentiles_ms(stage[:, i])
            lines.append(f"| {name} | {p50:.3f} | {p99:.3f} |")
        return "\n".join(lines)

    def close(self) -> None:
        """Stop the update thread and the server."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.server.stop()
