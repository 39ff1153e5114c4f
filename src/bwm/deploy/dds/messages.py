"""The `unitree_hg` low-level messages of the G1, as data: field layout and CycloneDDS types.

Written from the published IDL (`unitree_hg/msg/dds_`: MotorCmd_, LowCmd_, MotorState_,
IMUState_, LowState_); every array has 35 motor slots, of which the 29-DoF G1 uses the first
29 in Unitree's joint order (the order of `bwm.robots.g1.G1_JOINT_NAMES`).

Each message is described once, as a nested field list (`LOW_CMD`, `LOW_STATE`, `IMU_STATE`):
`bwm.deploy.dds.codec` derives both byte layouts from it, the CDR one on the wire and the C
struct one the CRC covers. The CycloneDDS classes of `bwm.deploy.dds.idl` carry the same fields
(the topics' type names and XTypes information); a test checks that the codec's bytes equal
their serialization.
"""

from __future__ import annotations

NUM_MOTORS = 35
"""Motor slots in every `unitree_hg` message (the G1 29-DoF uses 0..28)."""
TOPIC_LOW_CMD = "rt/lowcmd"
"""Commands to the motor drivers."""
TOPIC_LOW_STATE = "rt/lowstate"
"""Joint and pelvis IMU state, 500 Hz."""
TOPIC_TORSO_IMU = "rt/secondary_imu"
"""The torso IMU (an IMUState_), whose accelerometer is in s_t."""

MODE_PR = 0
"""`mode_pr` 0: ankle joints commanded as pitch/roll (PR), the joints of the MJCF; 1 is A/B."""
MOTOR_ENABLE = 1
"""`MotorCmd_.mode` 1: the motor driver runs the PD law; 0 leaves it off."""

Spec = tuple[tuple[str, "str | Spec", int], ...]
"""A struct: (field, numpy dtype or nested struct, array length) in declaration order."""

MOTOR_CMD: Spec = (
    ("mode", "u1", 1),
    ("q", "<f4", 1),
    ("dq", "<f4", 1),
    ("tau", "<f4", 1),
    ("kp", "<f4", 1),
    ("kd", "<f4", 1),
    ("reserve", "<u4", 1),
)
LOW_CMD: Spec = (
    ("mode_pr", "u1", 1),
    ("mode_machine", "u1", 1),
    ("motor_cmd", MOTOR_CMD, NUM_MOTORS),
    ("reserve", "<u4", 4),
    ("crc", "<u4", 1),
)
IMU_STATE: Spec = (
    ("quaternion", "<f4", 4),
    ("gyroscope", "<f4", 3),
    ("accelerometer", "<f4", 3),
    ("rpy", "<f4", 3),
    ("temperature", "<i2", 1),
)
MOTOR_STATE: Spec = (
    ("mode", "u1", 1),
    ("q", "<f4", 1),
    ("dq", "<f4", 1),
    ("ddq", "<f4", 1),
    ("tau_est", "<f4", 1),
    ("temperature", "<i2", 2),
    ("vol", "<f4", 1),
    ("sensor", "<u4", 2),
    ("motorstate", "<u4", 1),
    ("reserve", "<u4", 4),
)
LOW_STATE: Spec = (
    ("version", "<u4", 2),
    ("mode_pr", "u1", 1),
    ("mode_machine", "u1", 1),
    ("tick", "<u4", 1),
    ("imu_state", IMU_STATE, 1),
    ("motor_state", MOTOR_STATE, NUM_MOTORS),
    ("wireless_remote", "u1", 40),
    ("reserve", "<u4", 4),
    ("crc", "<u4", 1),
)
