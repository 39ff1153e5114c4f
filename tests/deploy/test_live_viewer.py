"""The viewer in headless Chromium: the page loads, the robot, ghost and slider are there."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from tests.conftest import standing_motion
from tests.deploy.cdp import CHROMIUM

from bwm.controller import Controller
from bwm.deploy.loop import LiveLoop, LoopCfg
from bwm.deploy.sources import FileSource
from bwm.motion.motion import Motion
from bwm.terrain.box import Box, Terrain

pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason=f"{CHROMIUM} absent: apt-get install -y chromium"
)


SCENE = (slice(160, 640), slice(100, 930))
"""Rows and columns of the 3D view clear of the GUI panel, the notice and the axes gizmo."""


def _scene_pixels(png) -> tuple[int, int]:
    """(orange robot pixels, translucent blue ghost pixels) in the 3D view."""
    import imageio.v2 as imageio

    img = imageio.imread(png)[..., :3].astype(int)[SCENE]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 120) & (r > g + 50) & (g > b + 20)
    blue = (b > 150) & (b > r + 30)
    return int(orange.sum()), int(blue.sum())


def _press_slider_left(page, tries: int = 3) -> float:
    """Focus the R_safe slider and press the left arrow; returns the value the page shows."""
    for _ in range(tries):
        page.evaluate("document.querySelector('[role=slider]').focus()")
        for kind in ("keyDown", "keyUp"):
            page.call(
                "Input.dispatchKeyEvent",
                type=kind,
                key="ArrowLeft",
                code="ArrowLeft",
                windowsVirtualKeyCode=37,
            )
        moved = "document.querySelector('[role=slider]').getAttribute('aria-valuenow') !== '3'"
        if page.wait_for(moved, 5):
            break
    return float(
        page.evaluate("document.querySelector('[role=slider]').getAttribute('aria-valuenow')")
    )


def _wait(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_viewer_page_shows_scene_and_slider(small_model, plant, g1, tmp_path, one_thread):
    from tests.deploy.cdp import Browser

    from bwm.deploy.viewer import LiveViewer, ViewerCfg

    walk = standing_motion(g1, num_frames=1500, yaw_rate_rad_s=0.1)
    # Standing in place, so the ghost stays in the camera's view.
    motion = Motion(
        name="in_place",
        fps=walk.fps,
        root_pos_w=np.repeat(walk.root_pos_w[:1], 1500, 0),
        root_quat_w=walk.root_quat_w,
        joint_pos=walk.joint_pos,
        joint_names=walk.joint_names,
    )
    plant.set_pose(plant.qpos_of(motion.root_pos_w[0], motion.root_quat_w[0], motion.joint_pos[0]))
    box = Box(
        center=np.array([1.0, 1.0, 0.1]),
        quat=np.array([1.0, 0, 0, 0]),
        half_extents=np.full(3, 0.1),
    )
    plant.set_terrain(Terrain(boxes=(box,)))
    loop = LiveLoop(
        Controller(small_model, 3.0), FileSource(motion), plant, LoopCfg(max_duration_s=60)
    )
    viewer = LiveViewer(loop, ViewerCfg(port=0)).start()
    thread = threading.Thread(target=loop.run, daemon=True)
    thread.start()
    try:
        with Browser() as page:
            page.goto(viewer.url)
            assert page.wait_for("!!document.querySelector('[role=slider]')", 60)
            assert page.evaluate("document.body.innerText.includes('R_safe')")
            assert page.evaluate("document.querySelectorAll('canvas').length") >= 1
            shown = _press_slider_left(page)
            assert shown < 3.0
            # The slider's value reaches the controller (the loop applies it at its next step).
            assert _wait(lambda: loop.controller.r_safe == pytest.approx(shown))
            assert page.wait_for(f"document.body.innerText.includes('R_safe {shown:.2f}')", 30)
            for _ in range(10):  # the meshes stream in after the GUI; give them time
                png = page.screenshot(tmp_path / "viewer.png")
                if min(_scene_pixels(png)) > 200:
                    break
                time.sleep(1.0)
    finally:
        loop.stop()
        thread.join(timeout=10)
        viewer.close()
        loop.close()
    print(f"screenshot: {png}")
    r = loop.log.column("r_safe")
    changed = np.flatnonzero(np.isclose(r, shown))
    assert (
        changed.size and (r[: changed[0]] == 3.0).all() and np.isclose(r[changed[0] :], shown).all()
    )
    robot_px, ghost_px = _scene_pixels(png)
    assert robot_px > 500, f"robot not drawn ({robot_px} orange pixels in {png})"
    assert ghost_px > 200, f"reference ghost not drawn ({ghost_px} blue pixels in {png})"
