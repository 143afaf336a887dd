"""The MAVLink protocol module both ends share, and px4_link's MAVLink as an ordinary input."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from cabletow import msgs
from cabletow.nodes.px4_link import MAVLINK_RX, MAVLINK_TX, Px4LinkNode
from cabletow.quadrotor import px4_protocol as P
from cabletow.shells.px4_link import MavlinkShell
from cabletow.runtime import wire
from cabletow.runtime.node import Inbox

ENC = P.mavlink_codec(1, 1)


def frame(m) -> bytes:
    return m.pack(ENC)


def test_split_frames_cuts_back_to_back_frames_and_keeps_a_garbled_tail():
    a = frame(mavlink.MAVLink_attitude_quaternion_message(1230, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3))
    b = frame(P.onboard_heartbeat())
    assert P.split_frames(a + b) == [a, b]
    assert P.split_frames(a + b"\x00garbage") == [a, b"\x00garbage"]
    assert P.split_frames(a[:-3]) == [a[:-3]]  # truncated: one chunk, for the parser to reject
    assert P.split_frames(b"") == []


def test_telemetry_stamp_reads_time_boot_ms_of_the_tick_marking_frames_only():
    att = frame(mavlink.MAVLink_attitude_quaternion_message(70_000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    pos = frame(mavlink.MAVLink_local_position_ned_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # payload trimmed to 1 byte
    assert P.telemetry_stamp(att) == ("ATTITUDE_QUATERNION", 70_000)
    assert P.telemetry_stamp(pos) == ("LOCAL_POSITION_NED", 0)
    assert P.telemetry_stamp(frame(P.onboard_heartbeat())) is None
    assert P.telemetry_stamp(b"\xfd\x09garbage") is None


def test_builders_and_the_emulator_side_checks_agree():
    sp = P.rates_thrust_setpoint(2**32 + 5, (1, 1), (0.1, -0.2, 0.3), 0.6)
    assert sp.time_boot_ms == 5 and P.is_rates_thrust_setpoint(sp)
    sp.type_mask |= mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    assert not P.is_rates_thrust_setpoint(sp)
    assert P.requested_mode(P.set_mode((1, 1), P.MODE_LAND)) == P.MODE_LAND
    assert P.requested_mode(P.set_mode((1, 1), (P.PX4_MAIN_MODE_OFFBOARD, 3))) == P.MODE_OFFBOARD  # sub only in AUTO
    arm = P.arm_disarm((1, 1), True, confirmation=300)
    assert arm.param1 == 1.0 and arm.confirmation == 255 and not P.is_forced(arm)
    assert P.set_message_interval((1, 1), 31, 0.0).param2 == -1.0
    assert P.decode_custom_mode(P.encode_custom_mode(*P.MODE_LOITER)) == P.MODE_LOITER


def rx(data: bytes, utime: int = 0) -> msgs.mavlink_frames_t:
    m = msgs.mavlink_frames_t()
    m.utime, m.data, m.n_bytes, m.n_frames = utime, data, len(data), 1
    return m


def test_garbled_frames_on_the_inbox_are_counted_and_dropped():
    dut = Px4LinkNode()
    hb = frame(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                 mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, 0, 3))
    bad = bytearray(hb)
    bad[-1] ^= 0xFF  # CRC broken
    out = dut.step(0.0, Inbox({}, {}, {MAVLINK_RX: [rx(bytes(bad) + hb)]}))
    assert dut.bad_frames == 1 and dut.status_values()["bad_frames"] == 1
    assert dut.logic.link_ok  # the good HEARTBEAT behind the broken one got through
    assert MAVLINK_TX in out
    out = dut.step(0.01, Inbox({}, {}, {MAVLINK_RX: [rx(b"\xfd\x09garbage" * 5, 10_000)]}))
    assert dut.bad_frames >= 2 and MAVLINK_TX in out  # garbage alone: counted, the loop goes on


class FakeConn:
    def __init__(self, datagrams):
        self.pending, self.sent = list(datagrams), []
        self.send_errors = self.rx_packets = 0

    def receive_datagrams(self):
        out, self.pending = self.pending, []
        self.rx_packets += len(out)
        return out

    def wait(self, timeout_s):
        return False

    def send(self, frames):
        self.sent += frames
        return len(frames)


def test_the_shell_hands_the_frames_over_as_px4_mavlink_rx_and_sends_tx_frame_by_frame():
    att = frame(mavlink.MAVLink_attitude_quaternion_message(10, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    pos = frame(mavlink.MAVLink_local_position_ned_message(10, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    conn, delivered = FakeConn([att + pos, b"junk"]), []
    dut = MavlinkShell(Px4LinkNode(), conn, lambda c, d: delivered.append((c, d)), wait_timeout_s=0.01,
                       log=lambda s: None)
    dut.pre_step(10_000)
    ((channel, data),) = delivered
    m = wire.decode(data, msgs.mavlink_frames_t)
    assert channel == MAVLINK_RX and bytes(m.data) == att + pos + b"junk" and m.n_frames == 3
    assert m.utime == 10_000 and dut.waiting and dut.timeouts == 0
    dut.pre_step(20_000)  # nothing comes: one bounded wait, then no more waiting
    assert dut.timeouts == 1 and not dut.waiting and len(delivered) == 1
    tx = msgs.mavlink_frames_t()
    tx.data = att + pos
    tx.n_bytes, tx.n_frames = len(tx.data), 2
    dut.transmit(wire.encode(tx))
    assert conn.sent == [att, pos] and MAVLINK_TX == "PX4_MAVLINK_TX"
