"""The A1's low-level UDP protocol: Unitree legged SDK 3.2's LowCmd and LowState datagrams.

The layout follows the SDK's ``comm.h`` (``#pragma pack(1)``, little-endian on the robot's ARM
and on x86): the structs are written out field by field below, with their sizes. Each datagram
ends with a CRC-32 that the SDK computes word-wise (``crc32_core``): over the first
``sizeof(struct) // 4 - 1`` little-endian 32-bit words, MSB first, polynomial 0x04C11DB7,
initial value 0xFFFFFFFF, no final XOR. That is CRC-32/MPEG-2 over each word's bytes in
big-endian order, which :func:`sdk_crc32` computes with zlib (bit-reflected input and output).

Joint order is the SDK's, the same as LOW_CMD / LOW_STATE: FR, FL, RR, RL legs, each (hip,
thigh, calf); the SDK's arrays hold 20 motors, of which the A1 uses the first 12. The IMU is in
the body frame (x forward, y left, z up); its quaternion is (w, x, y, z).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

SDK_VERSION = "unitree_legged_sdk 3.2 (A1)"
LOWLEVEL = 0xFF
"""``levelFlag`` of a low-level datagram."""
MOTOR_SERVO, MOTOR_IDLE = 0x0A, 0x00
"""Motor ``mode``: closed loop (tau + kp (q - q_des) + kd (dq - dq_des)), or off."""
N_MOTORS, N_SLOTS = 12, 20
ROBOT_IP, ROBOT_PORT, LOCAL_PORT = "192.168.123.10", 8007, 8080
"""The A1's motion controller's low-level address, and the SDK's local port for LOWLEVEL."""

HEAD = struct.Struct("<BHHIB")                 # levelFlag, commVersion, robotID, SN, bandWidth
MOTOR_CMD = struct.Struct("<B5f3I")            # mode, q, dq, tau, Kp, Kd, reserve[3]
MOTOR_STATE = struct.Struct("<B7fb2I")         # mode, q, dq, ddq, tauEst, q_raw, dq_raw, ddq_raw, temperature, reserve[2]
IMU = struct.Struct("<4f3f3f3fb")              # quaternion, gyroscope, accelerometer, rpy, temperature
CMD_TAIL = struct.Struct("<12B40BII")          # led[4] (r, g, b), wirelessRemote[40], reserve, crc
STATE_TAIL = struct.Struct("<4h4hI40BII")      # footForce[4], footForceEst[4], tick, wirelessRemote[40], reserve, crc

LOW_CMD_SIZE = HEAD.size + N_SLOTS * MOTOR_CMD.size + CMD_TAIL.size          # 10 + 660 + 60 = 730
LOW_STATE_SIZE = HEAD.size + IMU.size + N_SLOTS * MOTOR_STATE.size + STATE_TAIL.size  # 10 + 53 + 760 + 68 = 891
OFFSETS = {
    "low_cmd.motor_cmd": HEAD.size,
    "low_cmd.led": HEAD.size + N_SLOTS * MOTOR_CMD.size,
    "low_cmd.crc": LOW_CMD_SIZE - 4,
    "low_state.imu": HEAD.size,
    "low_state.motor_state": HEAD.size + IMU.size,
    "low_state.foot_force": HEAD.size + IMU.size + N_SLOTS * MOTOR_STATE.size,
    "low_state.tick": HEAD.size + IMU.size + N_SLOTS * MOTOR_STATE.size + 16,
    "low_state.crc": LOW_STATE_SIZE - 4,
}
"""Byte offsets of the fields the tests check against the SDK's layout."""

_REVERSE_BITS = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


class ProtocolError(ValueError):
    """A datagram that is not a valid LowCmd / LowState (wrong size, level, CRC)."""


def sdk_crc32(data: bytes) -> int:
    """The SDK's ``crc32_core`` over ``data``'s whole little-endian 32-bit words."""
    words = np.frombuffer(data[:len(data) // 4 * 4], dtype="<u4").byteswap().tobytes()
    reflected = zlib.crc32(words.translate(_REVERSE_BITS)) ^ 0xFFFFFFFF
    return int(f"{reflected:032b}"[::-1], 2)


def _seal(body: bytes, size: int) -> bytes:
    """``body`` (everything before the crc) with the CRC of its first ``size // 4 - 1`` words."""
    crc = sdk_crc32(body[:(size // 4 - 1) * 4])
    return body + struct.pack("<I", crc)


def _check(data: bytes, size: int, what: str) -> None:
    if len(data) != size:
        raise ProtocolError(f"{what}: {len(data)} bytes, {size} expected")
    crc = struct.unpack_from("<I", data, size - 4)[0]
    if crc != sdk_crc32(data[:(size // 4 - 1) * 4]):
        raise ProtocolError(f"{what}: CRC mismatch")
    if data[0] != LOWLEVEL:
        raise ProtocolError(f"{what}: levelFlag {data[0]:#x}, not LOWLEVEL")


@dataclass
class LowCmd:
    """The command to the 12 motors (SDK order), per motor: mode, q, dq, tau, kp, kd."""

    mode: np.ndarray = field(default_factory=lambda: np.full(N_MOTORS, MOTOR_SERVO, dtype=np.uint8))
    q: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    kp: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    kd: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))

    def pack(self) -> bytes:
        parts = [HEAD.pack(LOWLEVEL, 0, 0, 0, 0)]
        for i in range(N_SLOTS):
            if i < N_MOTORS:
                parts.append(MOTOR_CMD.pack(int(self.mode[i]), self.q[i], self.dq[i], self.tau[i], self.kp[i],
                                            self.kd[i], 0, 0, 0))
            else:
                parts.append(MOTOR_CMD.pack(MOTOR_IDLE, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0))
        parts.append(CMD_TAIL.pack(*([0] * 52), 0, 0)[:-4])
        return _seal(b"".join(parts), LOW_CMD_SIZE)

    @classmethod
    def unpack(cls, data: bytes) -> "LowCmd":
        _check(data, LOW_CMD_SIZE, "LowCmd")
        rows = [MOTOR_CMD.unpack_from(data, HEAD.size + i * MOTOR_CMD.size) for i in range(N_MOTORS)]
        a = np.array([r[:6] for r in rows], dtype=float)
        if not np.all(np.isfinite(a)):
            raise ProtocolError("LowCmd: non-finite motor command")
        return cls(a[:, 0].astype(np.uint8), a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5])


@dataclass
class LowState:
    """What the motion controller reports: IMU, the 12 motors, the four foot sensors, its tick."""

    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    gyroscope: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accelerometer: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    tau_est: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    foot_force: np.ndarray = field(default_factory=lambda: np.zeros(4))
    """Raw sensor counts (int16 on the wire)."""
    tick_us: int = 0

    def pack(self) -> bytes:
        parts = [HEAD.pack(LOWLEVEL, 0, 0, 0, 0),
                 IMU.pack(*self.quaternion, *self.gyroscope, *self.accelerometer, 0.0, 0.0, 0.0, 0)]
        for i in range(N_SLOTS):
            if i < N_MOTORS:
                parts.append(MOTOR_STATE.pack(MOTOR_SERVO, self.q[i], self.dq[i], 0.0, self.tau_est[i], self.q[i],
                                              self.dq[i], 0.0, 0, 0, 0))
            else:
                parts.append(MOTOR_STATE.pack(0, *([0.0] * 7), 0, 0, 0))
        force = np.clip(np.round(self.foot_force), -32768, 32767).astype(int)
        parts.append(STATE_TAIL.pack(*force, *force, self.tick_us & 0xFFFFFFFF, *([0] * 40), 0, 0)[:-4])
        return _seal(b"".join(parts), LOW_STATE_SIZE)

    @classmethod
    def unpack(cls, data: bytes) -> "LowState":
        _check(data, LOW_STATE_SIZE, "LowState")
        imu = IMU.unpack_from(data, HEAD.size)
        base = HEAD.size + IMU.size
        rows = np.array([MOTOR_STATE.unpack_from(data, base + i * MOTOR_STATE.size)[1:5] for i in range(N_MOTORS)])
        tail = STATE_TAIL.unpack_from(data, base + N_SLOTS * MOTOR_STATE.size)
        s = cls(np.array(imu[0:4]), np.array(imu[4:7]), np.array(imu[7:10]), rows[:, 0], rows[:, 1], rows[:, 3],
                np.array(tail[0:4], dtype=float), int(tail[8]))
        if not all(np.all(np.isfinite(v)) for v in (s.quaternion, s.gyroscope, s.accelerometer, s.q, s.dq, s.tau_est)):
            raise ProtocolError("LowState: non-finite value")
        return s
