"""The `unitree_hg` message classes CycloneDDS publishes under (type names and XTypes data).

Field for field the structs of `bwm.deploy.dds.messages` (a test checks that `Codec` writes
the bytes these classes serialize to); the live path reads and writes the bytes through
`bwm.deploy.dds.codec` instead of building a Python object per motor. No postponed
annotations here: CycloneDDS resolves the field types from this module's names.
"""

from dataclasses import dataclass

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as t

from bwm.deploy.dds.messages import NUM_MOTORS

_NS = "unitree_hg.msg.dds_."


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorCmd_(idl.IdlStruct, typename=_NS + "MotorCmd_"):
    """One motor's command: mode, PD target q and dq, feed-forward tau, gains kp and kd."""

    mode: t.uint8
    q: t.float32
    dq: t.float32
    tau: t.float32
    kp: t.float32
    kd: t.float32
    reserve: t.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowCmd_(idl.IdlStruct, typename=_NS + "LowCmd_"):
    """`rt/lowcmd`."""

    mode_pr: t.uint8
    mode_machine: t.uint8
    motor_cmd: t.array[MotorCmd_, NUM_MOTORS]
    reserve: t.array[t.uint32, 4]
    crc: t.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IMUState_(idl.IdlStruct, typename=_NS + "IMUState_"):
    """An IMU: quaternion w, x, y, z, gyro (rad/s) and accelerometer (m/s^2) in its frame."""

    quaternion: t.array[t.float32, 4]
    gyroscope: t.array[t.float32, 3]
    accelerometer: t.array[t.float32, 3]
    rpy: t.array[t.float32, 3]
    temperature: t.int16


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorState_(idl.IdlStruct, typename=_NS + "MotorState_"):
    """One motor's state: q, dq, ddq, estimated torque, temperatures, voltage."""

    mode: t.uint8
    q: t.float32
    dq: t.float32
    ddq: t.float32
    tau_est: t.float32
    temperature: t.array[t.int16, 2]
    vol: t.float32
    sensor: t.array[t.uint32, 2]
    motorstate: t.uint32
    reserve: t.array[t.uint32, 4]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowState_(idl.IdlStruct, typename=_NS + "LowState_"):
    """`rt/lowstate`."""

    version: t.array[t.uint32, 2]
    mode_pr: t.uint8
    mode_machine: t.uint8
    tick: t.uint32
    imu_state: IMUState_
    motor_state: t.array[MotorState_, NUM_MOTORS]
    wireless_remote: t.array[t.uint8, 40]
    reserve: t.array[t.uint32, 4]
    crc: t.uint32
