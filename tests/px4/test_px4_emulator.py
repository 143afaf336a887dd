"""The PX4 emulator answers a plain pymavlink client as PX4 would (UDP loopback, sim time)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cabletow.math import so3
from cabletow.models.quadrotor import DEFAULT, GRAVITY_M_S2
from cabletow.quadrotor.px4_protocol import MODE_LAND, MODE_LOITER, MODE_OFFBOARD, MODE_POSCTL, decode_custom_mode
from cabletow.sim.px4_emulator import Px4Logic
from cabletow.sim.px4_emulator_params import Px4EmulatorParams
from cabletow.types import QuadrotorState

from .harness import EmulatorRig
from .rigid_body import RigidBody

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CUSTOM = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


@pytest.fixture
def rig():
    r = EmulatorRig()
    yield r
    r.close()


def acks(rig, command, since_s=-1.0):
    return [m.result for m in rig.of_type("COMMAND_ACK", since_s) if m.command == command]


def mode_of(hb):
    return decode_custom_mode(hb.custom_mode)


def stream_setpoints(thrust, every_ms=20):
    def fn(r):
        if r.k % every_ms == 0:
            r.setpoint(thrust)
    return fn


def test_thrust_curve_hovers_at_hover_throttle_and_inverts():
    dut = Px4Logic()
    weight = DEFAULT.mass_kg * GRAVITY_M_S2
    assert math.isclose(dut.throttle_to_thrust_n(0.5), weight, rel_tol=1e-12)
    assert math.isclose(dut.throttle_to_thrust_n(1.0), 4 * DEFAULT.rotor_max_thrust_n)
    assert dut.throttle_to_thrust_n(0.0) == 0.0
    for u in np.linspace(0, 1, 11):
        assert math.isclose(dut.thrust_n_to_throttle(dut.throttle_to_thrust_n(u)), u, abs_tol=1e-12)
    assert 0.0 < dut.thrust_model_factor < 1.0


def test_heartbeat_identifies_a_px4_quadrotor(rig):
    rig.run(2.5)
    hbs = rig.of_type("HEARTBEAT")
    assert len(hbs) == 3  # 1 Hz: t = 0, 1, 2 s
    hb = hbs[0]
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert mode_of(hb) == MODE_POSCTL
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1


def test_default_onboard_stream_rates_and_contents(rig):
    rig.body.p[:] = (1.0, 2.0, 0.0)  # 1 m east, 2 m north
    rig.body.q = so3.euler_zyx_to_quat((0.0, 0.0, math.pi / 2))  # nose north
    rig.run(2.0)
    counts = {n: len(rig.of_type(n, since_s=0.0005)) for n in
              ("ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE")}
    assert counts == {"ATTITUDE_QUATERNION": 100, "HIGHRES_IMU": 100, "LOCAL_POSITION_NED": 60,
                      "ATTITUDE": 200, "EXTENDED_SYS_STATE": 10}
    lp = rig.of_type("LOCAL_POSITION_NED")[-1]
    assert (lp.x, lp.y, lp.z) == pytest.approx((2.0, 1.0, 0.0))
    aq = rig.of_type("ATTITUDE_QUATERNION")[-1]
    assert (aq.q1, aq.q2, aq.q3, aq.q4) == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)  # yaw 0 NED
    imu = rig.of_type("HIGHRES_IMU")[-1]
    assert imu.zacc == pytest.approx(-GRAVITY_M_S2)  # FRD specific force at rest
    assert imu.time_usec == 2_000_000 and aq.time_boot_ms == 2000  # sim time is boot time
    assert rig.of_type("EXTENDED_SYS_STATE")[-1].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_arming_is_acked_and_shown_in_heartbeat(rig):
    rig.run(0.1)
    rig.command(ARM, 1.0)
    rig.run(1.5)
    assert acks(rig, ARM) == [mavlink.MAV_RESULT_ACCEPTED]
    hb = rig.of_type("HEARTBEAT")[-1]
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE


def test_unused_command_params_may_be_nan_as_mavsdk_sends_them(rig):
    nan = math.nan
    rig.run(0.6, stream_setpoints(0.0))
    rig.command(SET_MODE, CUSTOM, 6.0, nan, nan, nan, nan, nan)   # MAVSDK leaves unused params NaN
    rig.run(0.1, stream_setpoints(0.0))
    rig.command(ARM, 1.0, nan, nan, nan, nan, nan, nan)
    rig.run(0.1, stream_setpoints(0.0))
    assert acks(rig, SET_MODE) == [mavlink.MAV_RESULT_ACCEPTED] and acks(rig, ARM) == [mavlink.MAV_RESULT_ACCEPTED]
    assert rig.emu.logic.armed and rig.emu.logic.mode == MODE_OFFBOARD
    rig.command(ARM, nan, 0.0)                                    # a NaN where the command needs a value
    rig.run(0.1, stream_setpoints(0.0))
    assert acks(rig, ARM)[-1] == mavlink.MAV_RESULT_DENIED and rig.emu.logic.armed
    assert any("param1 not finite" in str(m.text) for m in rig.of_type("STATUSTEXT"))


def test_arming_denied_with_reason_when_tilted():
    rig = EmulatorRig(body=RigidBody())
    rig.body.q = so3.euler_zyx_to_quat((1.0, 0.0, 0.0))
    try:
        rig.run(0.1)
        rig.command(ARM, 1.0)
        rig.run(0.1)
        assert acks(rig, ARM) == [mavlink.MAV_RESULT_DENIED]
        assert any(b"tilted" in m.text.encode() if isinstance(m.text, str) else b"tilted" in m.text
                   for m in rig.of_type("STATUSTEXT"))
        assert not rig.emu.logic.armed
    finally:
        rig.close()


def test_offboard_denied_without_setpoint_stream_then_accepted_with_one(rig):
    rig.run(0.1)
    rig.command(SET_MODE, CUSTOM, 6.0)
    rig.run(0.1)
    assert acks(rig, SET_MODE) == [mavlink.MAV_RESULT_DENIED]
    assert rig.emu.logic.mode == MODE_POSCTL
    rig.run(0.6, stream_setpoints(0.0))  # 50 Hz stream
    rig.command(SET_MODE, CUSTOM, 6.0)
    rig.run(1.1, stream_setpoints(0.0))
    assert acks(rig, SET_MODE)[-1] == mavlink.MAV_RESULT_ACCEPTED
    assert mode_of(rig.of_type("HEARTBEAT")[-1]) == MODE_OFFBOARD


def test_slow_setpoint_stream_is_not_enough_for_offboard(rig):
    rig.run(1.0, stream_setpoints(0.0, every_ms=600))  # < 2 Hz
    rig.command(SET_MODE, CUSTOM, 6.0)
    rig.run(0.05)
    assert acks(rig, SET_MODE) == [mavlink.MAV_RESULT_DENIED]


def enter_offboard_armed(rig, thrust):
    rig.run(0.5, stream_setpoints(thrust))
    rig.command(SET_MODE, CUSTOM, 6.0)
    rig.run(0.02, stream_setpoints(thrust))
    rig.command(ARM, 1.0)
    rig.run(0.02, stream_setpoints(thrust))
    assert rig.emu.logic.armed and rig.emu.logic.mode == MODE_OFFBOARD


def test_thrust_above_hover_climbs_level_and_hover_thrust_does_not(rig):
    enter_offboard_armed(rig, 0.5)
    rig.run(1.0, stream_setpoints(0.5))
    assert rig.body.p[2] < 0.01  # exactly hover thrust: stays on the floor
    rig.run(2.0, stream_setpoints(0.6))
    assert rig.body.p[2] > 1.0 and rig.body.v[2] > 0.5
    assert np.linalg.norm(rig.body.p[:2]) < 0.05
    assert not rig.emu.logic.landed
    assert rig.of_type("EXTENDED_SYS_STATE")[-1].landed_state == mavlink.MAV_LANDED_STATE_IN_AIR


def test_body_rate_setpoint_is_tracked_in_frd(rig):
    enter_offboard_armed(rig, 0.55)
    rig.run(1.0, stream_setpoints(0.55))
    def yaw_right(r):
        if r.k % 10 == 0:
            r.setpoint(0.55, (0.0, 0.0, 0.5))
    rig.run(0.3, yaw_right)
    assert rig.body.w[2] == pytest.approx(-0.5, abs=0.05)  # yaw right in FRD = -z in FLU
    imu = rig.of_type("HIGHRES_IMU")[-1]
    assert imu.zgyro == pytest.approx(0.5, abs=0.05)


def test_disarm_denied_in_air_unless_forced(rig):
    enter_offboard_armed(rig, 0.6)
    rig.run(1.0, stream_setpoints(0.6))
    rig.command(ARM, 0.0)
    rig.run(0.02, stream_setpoints(0.6))
    assert acks(rig, ARM)[-1] == mavlink.MAV_RESULT_DENIED and rig.emu.logic.armed
    rig.command(ARM, 0.0, 21196.0)
    rig.run(0.02, stream_setpoints(0.6))
    assert acks(rig, ARM)[-1] == mavlink.MAV_RESULT_ACCEPTED and not rig.emu.logic.armed


def test_offboard_loss_failsafe_after_1s_holds_position(rig):
    enter_offboard_armed(rig, 0.6)
    rig.run(1.0, stream_setpoints(0.6))
    rig.run(0.3, stream_setpoints(0.5))
    t_stop = rig.t
    rig.run(0.95)
    assert rig.emu.logic.mode == MODE_OFFBOARD
    rig.run(0.1)
    assert rig.emu.logic.mode == MODE_LOITER and rig.emu.logic.failsafe
    z_capture = rig.emu.logic._hold_target[2]
    rig.run(5.0)
    hb = rig.of_type("HEARTBEAT")[-1]
    assert mode_of(hb) == MODE_LOITER and hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert rig.body.p[2] == pytest.approx(z_capture, abs=0.15)
    assert np.linalg.norm(rig.body.v) < 0.1
    assert rig.t - t_stop > 6.0 and rig.emu.logic.armed


def test_offboard_loss_with_land_action_lands_and_disarms():
    rig = EmulatorRig(Px4EmulatorParams(offboard_loss_action="land"))
    try:
        enter_offboard_armed(rig, 0.6)
        rig.run(1.0, stream_setpoints(0.6))
        rig.run(0.2, stream_setpoints(0.5))
        rig.run(1.1)
        assert rig.emu.logic.mode == MODE_LAND
        rig.run(6.0)
        assert rig.body.v[2] == pytest.approx(-0.7, abs=0.1)  # MPC_LAND_SPEED descent
        rig.run(6.0)
        assert rig.body.p[2] == pytest.approx(0.0, abs=1e-9)
        assert rig.emu.logic.landed and not rig.emu.logic.armed
        assert not rig.of_type("HEARTBEAT")[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        rig.close()


def test_set_message_interval_changes_and_disables_a_stream(rig):
    rig.run(0.1)
    rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), 100_000.0)
    rig.run(0.01)
    t0 = rig.t
    rig.run(1.0)
    assert acks(rig, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_ACCEPTED]
    assert len(rig.of_type("ATTITUDE_QUATERNION", since_s=t0 + 0.0005)) == 10
    rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), -1.0)
    rig.run(0.01)
    t1 = rig.t
    rig.run(0.5)
    assert rig.of_type("ATTITUDE_QUATERNION", since_s=t1) == []
    rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), 0.0)
    rig.run(0.01)
    t2 = rig.t
    rig.run(1.0)
    assert len(rig.of_type("ATTITUDE_QUATERNION", since_s=t2 + 0.0005)) == 50  # default again


def test_unsupported_and_invalid_input_is_rejected_not_crashing(rig):
    rig.run(0.1)
    rig.setpoint(float("nan"))
    rig.setpoint(0.5, type_mask=0)  # attitude setpoints are not supported
    rig.command(mavlink.MAV_CMD_NAV_TAKEOFF)
    rig.command(SET_MODE, CUSTOM, 2.0)  # ALTCTL
    rig.client.port.sendto(b"\xfd\x09garbage" * 5, rig.emu.conn.local_address)
    rig.run(0.1)
    logic = rig.emu.logic
    assert logic.counters["rejected"] == 2 and logic.last_setpoint_time_boot_ms == -1
    assert acks(rig, mavlink.MAV_CMD_NAV_TAKEOFF) == [mavlink.MAV_RESULT_UNSUPPORTED]
    assert acks(rig, SET_MODE) == [mavlink.MAV_RESULT_DENIED]
    assert len(rig.of_type("HEARTBEAT")) == 1


def test_last_setpoint_time_and_wait_for_input(rig):
    rig.run(0.01)
    assert not rig.emu.wait_for_input(0.0)
    rig.client.mav.set_attitude_target_send(1234, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.3)
    assert rig.emu.wait_for_input(1.0)
    rig.emu.poll(rig.t)
    assert rig.emu.last_setpoint_time_boot_ms == 1234


def test_a_ticks_streams_go_out_with_the_pose_last():
    # px4_link in lockstep takes this tick's ATTITUDE_QUATERNION and LOCAL_POSITION_NED as the
    # tick's telemetry being complete: nothing of the tick may follow them
    dut = Px4Logic()
    dut.observe(0.0, QuadrotorState(t=0.0, p_world=np.zeros(3), v_world=np.zeros(3),
                                    quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0])))
    types = [m.get_type() for m in dut.due_messages(0.0)]
    assert set(types) >= {"HEARTBEAT", "EXTENDED_SYS_STATE", "HIGHRES_IMU", "ATTITUDE"}
    assert types[-2:] == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
