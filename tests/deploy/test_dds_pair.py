"""`bwm sim-bridge` and `bwm deploy` as processes on loopback (slow: two interpreters start)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.deploy.dds_fixtures import fresh_domain

pytestmark = pytest.mark.slow

PRETRAINED = Path(__file__).parents[2] / "src/bwm/pretrained/g1_distilled_holosoma_wbt.pt"


def test_deploy_tracks_a_clip_through_dds_as_play_does(samples, g1):
    from bwm.cli.deploy import play_qpos
    from bwm.deploy.dds.loopback import run_pair
    from bwm.deploy.dds.tracking import tracked_mpkpe_mm
    from bwm.motion.io import read_motion
    from bwm.sim.scene import SceneCfg, SceneModel

    clip = samples.root / "idle_turn_270_001__A048.npz"
    if not clip.exists():
        pytest.skip("sample clip idle_turn_270_001__A048 not fetched")
    result = run_pair(
        PRETRAINED,
        clip,
        domain_id=fresh_domain(),
        duration_s=5.0,
        deploy_args=("--ramp-s", "0", "--overrun-ticks", "50"),
    )
    assert result.deploy_rc == 0, result.deploy_out[-2000:]
    assert "Traceback" not in result.deploy_out + result.bridge_out
    report = result.report
    steps = report["policy_steps"]
    assert steps > 100 and report["fault"] is None
    if report["overruns"] > 0.05 * steps:
        pytest.xfail(f"the host did not hold 50 Hz ({report['overruns']} overruns in {steps})")
    scene = SceneModel.build(g1, SceneCfg())
    motion = read_motion(clip, g1.joint_names, fps=50.0)
    play, _ = play_qpos(PRETRAINED, clip, "training", steps)
    n = min(steps, len(result.robot_qpos), len(play))
    dds_mm, play_mm = (tracked_mpkpe_mm(scene, q[:n], motion) for q in (result.robot_qpos, play))
    dds_rel, play_rel = (
        tracked_mpkpe_mm(scene, q[:n], motion, root_relative=True)
        for q in (result.robot_qpos, play)
    )
    print(f"MPKPE over {n} steps, DDS against play: global {dds_mm:.1f} / {play_mm:.1f} mm, "
          f"about the pelvis {dds_rel:.1f} / {play_rel:.1f} mm")  # fmt: skip
    # About the pelvis: on this turning clip the world position drifts apart chaotically under
    # any perturbation (play itself with targets clipped 0.3 rad beyond the joint ranges, which
    # rarely bites, moves the global figure by 60 mm and this one by 2 mm).
    assert abs(dds_rel - play_rel) <= 10.0


def test_killing_the_bridge_ends_deploy_within_a_second(checkpoint_path, standing_file):
    domain = str(fresh_domain())
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    bwm = [sys.executable, "-m", "bwm"]
    bridge = subprocess.Popen(
        [*bwm, "sim-bridge", "--interface", "lo", "--domain-id", domain, "--duration-s", "120"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    args = (
        "deploy", str(checkpoint_path), "--interface", "lo", "--domain-id", domain,
        "--motion", str(standing_file), "--runtime", "torch", "--ramp-s", "0.2",
        "--overrun-ticks", "1000", "--duration-s", "60", "--no-keyboard",
    )  # fmt: skip
    deploy = subprocess.Popen(
        [*bwm, *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        out = []
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            line = deploy.stdout.readline()
            out.append(line)
            if "policy running" in line or not line:
                break
        assert "policy running" in out[-1], "".join(out)
        time.sleep(1.0)
        bridge.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        rest, _ = deploy.communicate(timeout=30.0)
        took = time.monotonic() - t0
    finally:
        for p in (bridge, deploy):
            if p.poll() is None:
                p.kill()
                p.wait()
    text = "".join(out) + rest
    assert deploy.returncode == 1, text
    assert "damping: no LowState" in text and "Traceback" not in text
    assert took < 1.0, f"deploy took {took:.2f} s to end"
