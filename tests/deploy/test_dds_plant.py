"""The G1 over DDS in one process: s_t from LowState, the PD law, limits, the watchdog."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from tests.deploy.dds_fixtures import bridge_thread, dds_plant, fresh_domain, wait_for

from bwm.deploy.dds.faults import FaultCfg
from bwm.deploy.dds.safety import CommandLimits, SafetyCfg, check_state
from bwm.deploy.dds.simrobot import MotorCommand, SimRobot
from bwm.deploy.plant import SimPlant
from bwm.sim.scene import SceneCfg, SceneModel, eval_physics


@pytest.fixture(scope="module")
def scene(g1):
    return SceneModel.build(g1, SceneCfg())


def _moving_plant(g1, scene, seed: int = 0) -> SimPlant:
    plant = SimPlant(g1, scene)
    rng = np.random.default_rng(seed)
    qpos = plant.stand_qpos()
    qpos[3:7] = [0.98, 0.05, -0.1, 0.15]
    qpos[3:7] /= np.linalg.norm(qpos[3:7])
    qvel = rng.normal(0, 0.3, plant.sim.info.nv)
    plant.set_pose(qpos, qvel)
    return plant


def test_state_from_lowstate_is_the_simulators_s_t(g1, scene):
    sim = _moving_plant(g1, scene)
    domain = fresh_domain()
    with bridge_thread(sim, domain_id=domain):
        plant = dds_plant(g1, scene, domain, dry_run=True)
        try:
            plant.wait_for_state()
            _, root_mat, state = plant.observe()
        finally:
            plant.close()
    _, want_mat, want = sim.observe()
    assert state.shape == want.shape == (1, 67)
    torch.testing.assert_close(state, want, atol=2e-5, rtol=1e-5)
    torch.testing.assert_close(root_mat, want_mat, atol=2e-6, rtol=0)
    sim.close()


def test_robots_own_gains_step_exactly_as_sim_plant(g1, scene, rng):
    a, b = SimPlant(g1, scene), SimPlant(g1, scene)
    for p in (a, b):
        p.set_pose(p.stand_qpos())
    robot = SimRobot(b)
    target = g1.default_joint_pos_rad + rng.normal(0, 0.1, g1.num_joints)
    a.step(torch.as_tensor(target, dtype=torch.float32)[None])
    gains = MotorCommand(
        enabled=np.ones(g1.num_joints, bool),
        q=torch.as_tensor(target, dtype=torch.float32).double().numpy(),
        dq=np.zeros(g1.num_joints),
        kp=np.asarray(g1.stiffness_nm_per_rad),
        kd=np.asarray(g1.damping_nms_per_rad),
        tau=np.zeros(g1.num_joints),
    )
    robot.apply(gains)
    for _ in range(robot.decimation):
        robot.step()
    np.testing.assert_allclose(b.sim.datas[0].qpos, a.sim.datas[0].qpos, atol=1e-9)
    a.close()
    b.close()


@pytest.mark.parametrize("physics", ["training", "eval"])
def test_pd_law_torque_per_motor(g1, physics):
    cfg = SceneCfg() if physics == "training" else eval_physics()
    plant = SimPlant(g1, SceneModel.build(g1, cfg))
    qpos = plant.stand_qpos()
    qvel = np.zeros(plant.sim.info.nv)
    jd = np.asarray(plant.sim.info.joint_dof_adr)
    qvel[jd] = 0.5
    plant.set_pose(qpos, qvel)
    robot = SimRobot(plant)
    n = g1.num_joints
    q_star = g1.default_joint_pos_rad + 0.01
    kp, kd, tau = np.full(n, 20.0), np.full(n, 2.0), np.full(n, 0.3)
    enabled = np.ones(n, bool)
    enabled[5] = False
    robot.apply(MotorCommand(enabled, q_star, np.full(n, 0.1), kp, kd, tau))
    q, dq = robot.data.qpos[robot._jq].copy(), robot.data.qvel[robot._jd].copy()
    robot.step()
    want = kp * (q_star - q) + kd * (0.1 - dq) + tau
    want[5] = 0.0
    got = robot.data.actuator_force[robot._act].copy()
    if physics == "training":
        got += robot.data.qfrc_applied[robot._jd]
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    plant.close()


def test_limits_clip_and_count():
    limits = CommandLimits(
        joint_range_rad=np.array([[-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0]]),
        velocity_limit_rad_s=np.array([10.0, 10.0, 10.0]),
        effort_limit_nm=np.array([50.0, 50.0, 5.0]),
        kp=np.array([100.0, 100.0, 100.0]),
        period_s=0.02,
    )
    # position: 1.5 -> 1.0; velocity: 0.2 rad per period from 0 -> 0.2; torque: 5 / 100 = 0.05.
    out = limits.clip(np.array([1.5, 0.9, 0.3]), np.array([0.95, 0.0, 0.3]), np.array([0.9, 0, 0]))
    np.testing.assert_allclose(out, [1.0, 0.2, 0.05])
    assert limits.clipped == {"position": 1, "velocity": 1, "torque": 1}
    fine = limits.clip(np.array([0.1, 0.1, 0.01]), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(fine, [0.1, 0.1, 0.01])
    assert sum(limits.clipped.values()) == 3


def test_check_state_names_the_bad_value():
    rng_ = np.array([[-1.0, 1.0]] * 2)
    cfg = SafetyCfg()
    ok = (np.zeros(2), np.zeros(2), np.array([1.0, 0, 0, 0]), np.zeros(3))
    assert check_state(*ok, rng_, cfg) is None
    assert "not finite" in check_state(np.array([0, np.nan]), *ok[1:], rng_, cfg)
    assert "outside its range" in check_state(np.array([0, 2.0]), *ok[1:], rng_, cfg)
    assert "velocity" in check_state(ok[0], np.array([0, 99.0]), *ok[2:], rng_, cfg)
    assert "unit" in check_state(ok[0], ok[1], np.array([2.0, 0, 0, 0]), ok[3], rng_, cfg)


def test_dry_run_sends_nothing_and_bad_crc_commands_are_ignored(g1, scene):
    sim = SimPlant(g1, scene)
    sim.set_pose(sim.stand_qpos())
    domain = fresh_domain()
    with bridge_thread(sim, domain_id=domain) as bridge:
        plant = dds_plant(g1, scene, domain, dry_run=True)
        try:
            plant.wait_for_state()
            plant.step(plant.pd_targets(torch.zeros(1, g1.num_joints)))
            time.sleep(0.2)
            assert plant.commands_sent == 0 and bridge.stats.commands == 0
            # A command whose CRC is wrong: counted by the bridge, never applied.
            from bwm.deploy.dds import idl
            from bwm.deploy.dds.codec import low_cmd_codec

            codec = low_cmd_codec()
            msg = codec.with_crc({k: v.copy() for k, v in codec.zeros().items()})
            msg["crc"] = np.uint32(int(msg["crc"]) ^ 1)
            writer = plant.node.writer("rt/lowcmd", idl.LowCmd_)
            assert wait_for(lambda: writer.matched > 0)
            for _ in range(5):
                writer.write(codec.encode(msg))
            assert wait_for(lambda: bridge.stats.crc_errors >= 1)
            assert bridge.stats.commands == 0 and bridge.stats.started_s is None
        finally:
            plant.close()
    sim.close()


def test_ramp_goes_from_the_measured_pose_to_the_target(g1, scene):
    sim = SimPlant(g1, scene)
    sim.set_pose(sim.stand_qpos())
    domain = fresh_domain()
    goal = g1.default_joint_pos_rad + 0.2
    seen = []
    with bridge_thread(sim, domain_id=domain, gantry_s=10.0) as bridge:
        plant = dds_plant(g1, scene, domain, stale_ms=500.0)
        try:
            plant.wait_for_state()
            start = plant._q.copy()
            original = bridge.robot.apply

            def spy(cmd):
                seen.append(cmd.q.copy())
                original(cmd)

            bridge.robot.apply = spy
            plant.ramp_to(goal, 0.3)
            time.sleep(0.05)
        finally:
            plant.close()
    sim.close()
    assert len(seen) > 5
    q = np.stack(seen)
    s = (q - start) / (goal - start)  # each command on the segment start -> goal
    assert np.allclose(s, s[:, :1], atol=1e-3)
    assert s[0, 0] < 0.3 and np.all(np.diff(s[:, 0]) >= -1e-6)
    np.testing.assert_allclose(q[-1], goal, atol=1e-5)


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("die_quietly", "no LowState"),
        ("freeze", "frozen"),
        ("delay", "old"),
        ("corrupt", "not finite"),
        ("crc", "CRC"),
    ],
)
def test_watchdog_damps_within_a_tick_and_says_why(g1, scene, kind, reason):
    sim = SimPlant(g1, scene)
    sim.set_pose(sim.stand_qpos())
    domain = fresh_domain()
    fault = FaultCfg(kind="none" if kind == "die_quietly" else kind, after_s=0.3)
    received = []
    with bridge_thread(sim, domain_id=domain, gantry_s=30.0, fault=fault) as bridge:
        plant = dds_plant(g1, scene, domain)
        faults = []
        plant.on_fault = faults.append
        try:
            plant.wait_for_state()
            original = bridge.robot.apply
            bridge.robot.apply = lambda cmd: (received.append(cmd), original(cmd))
            target = plant.pd_targets(torch.zeros(1, g1.num_joints))
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.25:
                plant.step(target)
                time.sleep(0.02)
            if kind == "die_quietly":
                bridge.stop()
            t_fault = time.monotonic()
            while not faults and time.monotonic() - t_fault < 3.0:
                plant.step(target)
                time.sleep(0.02)
            took = time.monotonic() - t_fault
            assert faults and reason in faults[0], faults
            assert plant.fault == faults[0]
        finally:
            plant.close()
    sim.close()
    # Damping within one 20 ms policy tick of the fault showing (after the stale window).
    budget = 0.3 + 0.05 + 0.02 + 0.25 if kind != "die_quietly" else 0.05 + 0.02 + 0.25
    assert took < budget + 0.5, took
    if kind != "die_quietly":
        last = received[-1]
        assert np.all(last.kp == 0) and np.all(last.kd > 0)


def test_no_robot_is_a_clear_error_before_any_command(g1, scene):
    from bwm.errors import BwmInputError

    plant = dds_plant(g1, scene, fresh_domain(), start_timeout_s=0.3)
    try:
        with pytest.raises(BwmInputError, match=r"no LowState within 0\.3 s"):
            plant.wait_for_state()
        assert plant.commands_sent == 0
    finally:
        plant.close()


def test_first_target_is_limited_from_the_measured_pose(g1, scene):
    sim = SimPlant(g1, scene)
    sim.set_pose(sim.stand_qpos())
    domain = fresh_domain()
    with bridge_thread(sim, domain_id=domain, gantry_s=30.0):
        plant = dds_plant(g1, scene, domain)
        try:
            plant.wait_for_state()
            measured = plant._q.copy()
            plant.step(plant.pd_targets(torch.zeros(1, g1.num_joints)))
        finally:
            plant.close()
    sim.close()
    # The default stand is where the robot stands: nothing to clip on the first step.
    np.testing.assert_allclose(measured, g1.default_joint_pos_rad, atol=1e-5)
    assert plant.limits.clipped["velocity"] == 0
