"""The A1's LowCmd / LowState datagrams against the legged SDK 3.2 layout and its CRC."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from cabletow.unitree import protocol as P


def sdk_crc32_reference(words: list[int]) -> int:
    """The SDK's crc32_core, bit by bit as it is written in C (the reference)."""
    crc = 0xFFFFFFFF
    for data in words:
        xbit = 1 << 31
        for _ in range(32):
            crc = ((crc << 1) ^ 0x04C11DB7) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
            if data & xbit:
                crc ^= 0x04C11DB7
            xbit >>= 1
    return crc


def test_sizes_and_offsets_are_the_sdk_layout() -> None:
    # comm.h with #pragma pack(1): MotorCmd 33 bytes, MotorState 38, IMU 53
    assert (P.MOTOR_CMD.itemsize, P.MOTOR_STATE.itemsize, P.IMU.itemsize) == (33, 38, 53)
    assert P.LOW_CMD_SIZE == 730 and P.LOW_STATE_SIZE == 891
    assert P.OFFSETS["low_cmd.motorCmd"] == 10 and P.OFFSETS["low_cmd.led"] == 670
    assert P.OFFSETS["low_cmd.wirelessRemote"] == 682 and P.OFFSETS["low_cmd.reserve"] == 722
    assert P.OFFSETS["low_cmd.crc"] == 726
    assert P.OFFSETS["low_state.imu"] == 10 and P.OFFSETS["low_state.motorState"] == 63
    assert P.OFFSETS["low_state.footForce"] == 823 and P.OFFSETS["low_state.footForceEst"] == 831
    assert P.OFFSETS["low_state.tick"] == 839 and P.OFFSETS["low_state.crc"] == 887
    # within the structs: MotorCmd q after mode, Kp after q, dq, tau; IMU's temperature last
    assert (P.MOTOR_CMD.fields["q"][1], P.MOTOR_CMD.fields["Kp"][1], P.IMU.fields["temperature"][1]) == (1, 13, 52)
    cmd = P.LowCmd(q=np.arange(12) * 0.1, kp=np.full(12, 20.0))
    data = cmd.pack()
    assert len(data) == 730 and data[0] == P.LOWLEVEL
    # motor 3 (FL hip) starts at 10 + 3 * 33: mode, then q as a little-endian float
    assert data[10 + 3 * 33] == P.MOTOR_SERVO
    assert struct.unpack_from("<f", data, 10 + 3 * 33 + 1)[0] == pytest.approx(0.3)
    assert struct.unpack_from("<f", data, 10 + 3 * 33 + 13)[0] == 20.0   # Kp after q, dq, tau


def test_crc_matches_the_sdk_algorithm_on_a_known_datagram() -> None:
    data = P.LowCmd(q=np.linspace(-1, 1, 12), tau=np.full(12, 0.5), kd=np.full(12, 1.0)).pack()
    n_words = P.LOW_CMD_SIZE // 4 - 1
    words = list(struct.unpack_from(f"<{n_words}I", data))
    assert struct.unpack_from("<I", data, P.LOW_CMD_SIZE - 4)[0] == sdk_crc32_reference(words)
    rng = np.random.default_rng(1)
    for _ in range(20):
        raw = rng.integers(0, 256, 4 * int(rng.integers(1, 60)), dtype=np.uint8).tobytes()
        assert P.sdk_crc32(raw) == sdk_crc32_reference(list(struct.unpack(f"<{len(raw) // 4}I", raw)))


def test_round_trip_and_garbled_datagrams_are_rejected() -> None:
    s = P.LowState(quaternion=np.array([0.99, 0.0, 0.141, 0.0]), gyroscope=np.array([0.1, -0.2, 0.3]),
                   accelerometer=np.array([0.0, 0.0, 9.81]), q=np.linspace(-0.5, 0.5, 12), dq=np.ones(12),
                   tau_est=np.full(12, -2.0), foot_force=np.array([30.0, 0.0, 31.4, 2.0]), tick_us=123456)
    back = P.LowState.unpack(s.pack())
    assert np.allclose(back.q, s.q, atol=1e-6) and np.allclose(back.quaternion, s.quaternion, atol=1e-6)
    assert list(back.foot_force) == [30, 0, 31, 2] and back.tick_us == 123456
    good = P.LowCmd(q=np.ones(12)).pack()
    assert np.allclose(P.LowCmd.unpack(good).q, 1.0)
    flipped = bytearray(good)
    flipped[100] ^= 0x10
    with pytest.raises(P.ProtocolError, match="CRC"):
        P.LowCmd.unpack(bytes(flipped))
    with pytest.raises(P.ProtocolError, match="bytes"):
        P.LowState.unpack(good)
    high = bytearray(good)
    high[0] = 0xEE
    with pytest.raises(P.ProtocolError, match="CRC|levelFlag"):
        P.LowCmd.unpack(bytes(high))
