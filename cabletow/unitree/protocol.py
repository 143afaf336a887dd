"""The A1's low-level UDP protocol: Unitree legged SDK 3.2's LowCmd and LowState datagrams.

The layout follows the SDK's ``comm.h`` (``#pragma pack(1)``, little-endian on the robot's ARM
and on x86), each struct written out below as a packed numpy dtype (numpy adds no padding to a
dtype built from a field list), which packs and unpacks a whole datagram at once.
Each datagram ends with a CRC-32 that the SDK computes word-wise (``crc32_core``): over the
first ``sizeof(struct) // 4 - 1`` little-endian 32-bit words, MSB first, polynomial 0x04C11DB7,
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
"""Motor ``mode``: closed loop (tau + kp (q_des - q) + kd (dq_des - dq)), or off."""
N_MOTORS, N_SLOTS = 12, 20
ROBOT_IP, ROBOT_PORT, LOCAL_PORT = "192.168.123.10", 8007, 8080
"""The A1's motion controller's low-level address, and the SDK's local port for LOWLEVEL."""

_HEAD = [("levelFlag", "u1"), ("commVersion", "<u2"), ("robotID", "<u2"), ("SN", "<u4"), ("bandWidth", "u1")]
MOTOR_CMD = np.dtype([("mode", "u1"), ("q", "<f4"), ("dq", "<f4"), ("tau", "<f4"), ("Kp", "<f4"), ("Kd", "<f4"),
                       ("reserve", "<u4", (3,))])
MOTOR_STATE = np.dtype([("mode", "u1"), ("q", "<f4"), ("dq", "<f4"), ("ddq", "<f4"), ("tauEst", "<f4"),
                         ("q_raw", "<f4"), ("dq_raw", "<f4"), ("ddq_raw", "<f4"), ("temperature", "i1"),
                         ("reserve", "<u4", (2,))])
IMU = np.dtype([("quaternion", "<f4", (4,)), ("gyroscope", "<f4", (3,)), ("accelerometer", "<f4", (3,)),
                 ("rpy", "<f4", (3,)), ("temperature", "i1")])
LOW_CMD_DTYPE = np.dtype(_HEAD + [("motorCmd", MOTOR_CMD, (N_SLOTS,)), ("led", "u1", (4, 3)),
                                  ("wirelessRemote", "u1", (40,)), ("reserve", "<u4"), ("crc", "<u4")])
LOW_STATE_DTYPE = np.dtype(_HEAD + [("imu", IMU), ("motorState", MOTOR_STATE, (N_SLOTS,)),
                                    ("footForce", "<i2", (4,)), ("footForceEst", "<i2", (4,)), ("tick", "<u4"),
                                    ("wirelessRemote", "u1", (40,)), ("reserve", "<u4"), ("crc", "<u4")])
LOW_CMD_SIZE, LOW_STATE_SIZE = LOW_CMD_DTYPE.itemsize, LOW_STATE_DTYPE.itemsize   # 730, 891 bytes
OFFSETS = {f"{name}.{fld}": dtype.fields[fld][1]
           for name, dtype in (("low_cmd", LOW_CMD_DTYPE), ("low_state", LOW_STATE_DTYPE))
           for fld in dtype.names}
"""Byte offset of each top-level field (``low_state.tick``, ``low_cmd.crc``, ...)."""

_REVERSE_BITS = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


class ProtocolError(ValueError):
    """A datagram that is not a valid LowCmd / LowState (wrong size, level, CRC, non-finite)."""


def sdk_crc32(data: bytes) -> int:
    """The SDK's ``crc32_core`` over ``data``'s whole little-endian 32-bit words."""
    words = np.frombuffer(data[:len(data) // 4 * 4], dtype="<u4").byteswap().tobytes()
    reflected = zlib.crc32(words.translate(_REVERSE_BITS)) ^ 0xFFFFFFFF
    return int(f"{reflected:032b}"[::-1], 2)


def _seal(record: np.ndarray) -> bytes:
    """The datagram of ``record``, its last field the CRC of its first ``size // 4 - 1`` words
    (as the SDK computes it; for 730 and 891 bytes these stop short of the crc field)."""
    body = record.tobytes()
    return body[:-4] + struct.pack("<I", sdk_crc32(body[:(len(body) // 4 - 1) * 4]))


def _record(data: bytes, dtype: np.dtype, what: str) -> np.void:
    if len(data) != dtype.itemsize:
        raise ProtocolError(f"{what}: {len(data)} bytes, {dtype.itemsize} expected")
    if struct.unpack_from("<I", data, len(data) - 4)[0] != sdk_crc32(data[:(len(data) // 4 - 1) * 4]):
        raise ProtocolError(f"{what}: CRC mismatch")
    if data[0] != LOWLEVEL:
        raise ProtocolError(f"{what}: levelFlag {data[0]:#x}, not LOWLEVEL")
    return np.frombuffer(data, dtype=dtype)[0]


@dataclass
class LowCmd:
    """The command to the 12 motors (SDK order), per motor: mode, q, dq, tau, kp, kd."""

    mode: np.ndarray = field(default_factory=lambda: np.full(N_MOTORS, MOTOR_SERVO, dtype=np.uint8))
    q: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    kp: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    kd: np.ndarray = field(default_factory=lambda: np.zeros(N_MOTORS))
    reserve: int = 0
    """The SDK's unused ``reserve`` word: unitree_link puts there the ``tick`` of the LowState
    the command answers (the motion controller ignores it; the sim plant's emulator matches
    commands to its ticks with it in lockstep)."""

    def pack(self) -> bytes:
        r = np.zeros(1, dtype=LOW_CMD_DTYPE)
        r["levelFlag"] = LOWLEVEL
        m = r["motorCmd"][0]
        m["mode"][:N_MOTORS] = self.mode
        m["q"][:N_MOTORS], m["dq"][:N_MOTORS], m["tau"][:N_MOTORS] = self.q, self.dq, self.tau
        m["Kp"][:N_MOTORS], m["Kd"][:N_MOTORS] = self.kp, self.kd
        r["reserve"] = self.reserve & 0xFFFFFFFF
        return _seal(r)

    @classmethod
    def unpack(cls, data: bytes) -> "LowCmd":
        r = _record(data, LOW_CMD_DTYPE, "LowCmd")
        m = r["motorCmd"][:N_MOTORS]
        out = cls(m["mode"].copy(), *(m[k].astype(float) for k in ("q", "dq", "tau", "Kp", "Kd")),
                  reserve=int(r["reserve"]))
        if not np.isfinite(np.concatenate([out.q, out.dq, out.tau, out.kp, out.kd])).all():
            raise ProtocolError("LowCmd: non-finite motor command")
        return out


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
    """The motion controller's clock [µs] (uint32 on the wire: wraps every 71.6 min)."""

    def pack(self) -> bytes:
        r = np.zeros(1, dtype=LOW_STATE_DTYPE)
        r["levelFlag"] = LOWLEVEL
        imu = r["imu"]
        imu["quaternion"], imu["gyroscope"], imu["accelerometer"] = self.quaternion, self.gyroscope, self.accelerometer
        m = r["motorState"][0]
        m["mode"][:N_MOTORS] = MOTOR_SERVO
        m["q"][:N_MOTORS] = m["q_raw"][:N_MOTORS] = self.q
        m["dq"][:N_MOTORS] = m["dq_raw"][:N_MOTORS] = self.dq
        m["tauEst"][:N_MOTORS] = self.tau_est
        force = np.clip(np.round(self.foot_force), -32768, 32767)
        r["footForce"] = r["footForceEst"] = force
        r["tick"] = self.tick_us & 0xFFFFFFFF
        return _seal(r)

    @classmethod
    def unpack(cls, data: bytes) -> "LowState":
        r = _record(data, LOW_STATE_DTYPE, "LowState")
        imu, m = r["imu"], r["motorState"][:N_MOTORS]
        s = cls(imu["quaternion"].astype(float), imu["gyroscope"].astype(float), imu["accelerometer"].astype(float),
                m["q"].astype(float), m["dq"].astype(float), m["tauEst"].astype(float),
                r["footForce"].astype(float), int(r["tick"]))
        if not np.isfinite(np.concatenate([s.quaternion, s.gyroscope, s.accelerometer, s.q, s.dq, s.tau_est])).all():
            raise ProtocolError("LowState: non-finite value")
        return s
