"""px4_link against the PX4 emulator over UDP loopback, and the link logic on its own."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cabletow.math import so3
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.quadrotor.px4_link import Px4LinkLogic
from cabletow.quadrotor.px4_link_bench import bench_px4_link_step
from cabletow.quadrotor.px4_link_params import Px4LinkParams
from cabletow.quadrotor.px4_protocol import MODE_LAND, encode_custom_mode
from cabletow.sim.px4_emulator_params import Px4EmulatorParams
from cabletow.types import QuadrotorCommand

from .harness import LinkRig

G = GRAVITY_M_S2


def altitude_hold(z_ref, kp=2.0, kd=2.5, att_p=5.0):
    """A stand-in for the MPC: altitude PD on thrust acceleration, level attitude by rates."""
    def ctrl(rig):
        s = rig.state
        if s is None:
            return None
        if not (s.armed and s.offboard):
            return QuadrotorCommand(t=s.t, thrust_accel=2.0, body_rates=np.zeros(3))
        a = G + kp * (z_ref - s.p_world[2]) - kd * s.v_world[2]
        r = so3.quat_to_rot(s.quat_wxyz)
        tilt_axis = np.cross(r[:, 2], [0.0, 0.0, 1.0])  # world axis to rotate body z to vertical
        rates = att_p * (r.T @ tilt_axis)
        return QuadrotorCommand(t=s.t, thrust_accel=float(a), body_rates=rates)
    return ctrl


def frozen_after(ctrl, t_freeze):
    """The controller's commands until t_freeze, then its last command forever (MPC hung)."""
    last = {}
    def fn(rig):
        if rig.t < t_freeze or "c" not in last:
            last["c"] = ctrl(rig)
        return last["c"]
    return fn


@pytest.fixture
def rig():
    r = LinkRig()
    yield r
    r.close()


def fly(rig, z_ref=1.5, duration=6.0, z_tol=0.05):
    rig.link.request("arm")
    rig.link.request("offboard")
    ok = rig.run(duration, altitude_hold(z_ref),
                 until=lambda r: r.state is not None and abs(r.state.p_world[2] - z_ref) < z_tol
                 and abs(r.state.v_world[2]) < 0.05 and r.t > 2.0)
    assert ok, (rig.status, rig.body.p)


def test_link_connects_and_publishes_state_in_enu(rig):
    rig.body.p[:] = (1.0, 2.0, 0.0)
    rig.run(1.5)
    st = rig.status
    assert st["link_ok"] and st["mode"] == "POSCTL" and not st["armed"] and st["landed"]
    assert rig.state.p_world == pytest.approx([1.0, 2.0, 0.0])
    assert rig.state.quat_wxyz == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert st["rejected"] == 0 and st["received"] > 100
    # it streams idle setpoints from the first heartbeat on, at >= 50 Hz
    assert rig.emu.logic.counters["setpoints"] >= 50 * 1.4
    assert rig.emu.logic.last_setpoint_time_boot_ms >= 1400
    # the link asked for 100 Hz attitude/position/IMU, and the emulator obliged
    for name in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU"):
        assert rig.emu.logic.stream_interval_s(name) == pytest.approx(0.01)
    assert rig.link.params.telemetry_rate_hz == 100.0 and st["command_denied"] == 0


def test_link_arms_enters_offboard_and_climbs_on_a_climb_command(rig):
    rig.link.request("arm")
    rig.link.request("offboard")
    assert rig.run(3.0, until=lambda r: r.status["armed"] and r.status["offboard"])
    assert rig.t >= 1.0  # offboard requested only after >= 1 s of setpoint stream
    assert rig.status["pending"] == []
    climb = lambda r: QuadrotorCommand(t=r.state.t, thrust_accel=G + 2.0, body_rates=np.zeros(3))
    z0 = rig.body.p[2]
    rig.run(1.5, climb)
    assert rig.body.p[2] - z0 > 0.8 and rig.state.v_world[2] > 1.5
    assert not rig.status["landed"] and rig.status["setpoint_source"] == "command"
    assert rig.emu.logic.mode == (6, 0)


def test_stale_command_falls_back_to_hover_then_lands_and_disarms(rig):
    fly(rig)
    t_freeze = rig.t
    ctrl = frozen_after(altitude_hold(1.5), t_freeze)
    rig.run(0.15, ctrl)
    st = rig.status
    assert st["setpoint_source"] == "hover" and st["stale_command_events"] == 1
    assert st["last_throttle"] == pytest.approx(st["hover_throttle"])
    assert rig.body.p[2] == pytest.approx(1.5, abs=0.1)
    rig.run(1.7, ctrl)
    assert rig.status["land_requests"] == 0 and rig.status["mode"] == "OFFBOARD"
    assert rig.body.p[2] == pytest.approx(1.5, abs=0.3)  # hover throttle held it
    rig.run(0.3, ctrl)
    assert rig.status["land_requests"] == 1 and rig.emu.logic.mode == MODE_LAND
    assert rig.run(10.0, ctrl, until=lambda r: not r.status["armed"])
    assert rig.body.p[2] == 0.0 and rig.status["landed"] and rig.status["land_requests"] == 1


def test_link_detects_a_silent_autopilot(rig):
    rig.run(1.2)
    assert rig.status["link_ok"]
    rig.autopilot_alive = False  # last heartbeat was at t = 1.0 s
    rig.run(0.7)
    assert rig.status["link_ok"]
    rig.run(0.3)
    assert not rig.status["link_ok"] and rig.status["link_lost_events"] == 1
    rig.autopilot_alive = True
    rig.run(1.1)
    assert rig.status["link_ok"] and rig.status["link_lost_events"] == 1


def test_calibration_learns_the_true_hover_throttle():
    rig = LinkRig(emu_params=Px4EmulatorParams(hover_throttle=0.56))
    try:
        fly(rig, duration=8.0, z_tol=1.0)
        assert rig.link.hover_throttle == 0.5
        rig.link.request("calibrate_start")
        rig.run(10.0, altitude_hold(1.5))
        assert rig.link.hover_throttle == pytest.approx(0.56, abs=0.005)
        rig.link.request("calibrate_stop")
        assert rig.link.throttle_for_accel(G) == pytest.approx(0.56, abs=0.005)
    finally:
        rig.close()


def test_link_logic_replays_deterministically(rig):
    fly(rig, duration=6.0)
    replay = Px4LinkLogic()
    replay.request("arm")
    replay.request("offboard")
    fresh = Px4LinkLogic()
    fresh.request("arm")
    fresh.request("offboard")
    for t, inbound, cmd in rig.log:
        a = replay.step(t, inbound, cmd)
        b = fresh.step(t, inbound, cmd)
        assert [m.to_dict() for m in a.messages] == [m.to_dict() for m in b.messages]
        assert a.status == b.status
    assert replay.status() == rig.link.status()


# ----------------------------------------------------------------------------- pure logic
def heartbeat(armed=False, mode=(3, 0)):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    m = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                          encode_custom_mode(*mode), mavlink.MAV_STATE_STANDBY, 3)
    m.pack(mavlink.MAVLink(None, 1, 1))  # sets the source system/component header
    return m


def from_autopilot(m):
    m.pack(mavlink.MAVLink(None, 1, 1))
    return m


def test_arm_request_retries_with_exponential_backoff():
    dut = Px4LinkLogic(Px4LinkParams(retry_initial_s=0.3, retry_backoff=2.0, retry_max_s=2.0))
    dut.request("arm")
    sent_at = []
    for k in range(300):
        t = k * 0.01
        dut.request("arm")  # asserted as a level every cycle: must not reset the schedule
        out = dut.step(t, [heartbeat()] if k % 10 == 0 else [], None)
        sent_at += [t for m in out.messages if m.get_type() == "COMMAND_LONG"
                    and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert sent_at == pytest.approx([0.0, 0.3, 0.9, 2.1])
    assert dut.status()["command_retries"] == 3 and dut.status()["pending"] == ["arm"]
    out = dut.step(3.0, [heartbeat(armed=True)], None)
    assert dut.status()["pending"] == [] and dut.status()["armed"]


def test_no_output_before_an_autopilot_heartbeat_and_gcs_heartbeats_are_ignored():
    dut = Px4LinkLogic()
    gcs = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    out = dut.step(0.0, [from_autopilot(gcs)], None)
    assert out.messages == [] and not out.status["link_ok"]
    out = dut.step(0.01, [heartbeat()], None)
    types = [m.get_type() for m in out.messages]
    assert types == ["HEARTBEAT"] + ["COMMAND_LONG"] * 3 + ["SET_ATTITUDE_TARGET"]
    assert out.status["link_ok"]
    assert {(m.param1, m.param2) for m in out.messages[1:4]} == {
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 10_000.0),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10_000.0), (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 10_000.0)}
    sp = out.messages[-1]
    assert sp.type_mask == 128 and sp.thrust == pytest.approx(Px4LinkParams().idle_throttle)


def test_non_finite_telemetry_and_commands_are_rejected():
    dut = Px4LinkLogic()
    dut.step(0.0, [heartbeat()], None)
    bad_q = from_autopilot(mavlink.MAVLink_attitude_quaternion_message(10, math.nan, 0, 0, 0, 0, 0, 0))
    bad_p = from_autopilot(mavlink.MAVLink_local_position_ned_message(10, 0, math.inf, 0, 0, 0, 0))
    big_q = from_autopilot(mavlink.MAVLink_attitude_quaternion_message(10, 2.0, 0, 0, 0, 0, 0, 0))
    out = dut.step(0.01, [bad_q, bad_p, big_q], None)
    assert out.state is None and out.status["rejected"] == 3
    good_q = from_autopilot(mavlink.MAVLink_attitude_quaternion_message(20, 1, 0, 0, 0, 0.1, 0.2, 0.3))
    good_p = from_autopilot(mavlink.MAVLink_local_position_ned_message(20, 1, 2, -3, 0, 0, -1))
    out = dut.step(0.02, [good_q, good_p], QuadrotorCommand(0.02, math.nan, np.zeros(3)))
    assert out.status["rejected"] == 4
    s = out.state
    assert s.t == pytest.approx(0.02) and s.p_world == pytest.approx([2, 1, 3]) and s.v_world[2] == 1.0
    assert s.omega_body == pytest.approx([0.1, -0.2, -0.3])
    assert s.quat_wxyz == pytest.approx(so3.euler_zyx_to_quat((0, 0, math.pi / 2)))
    sp = [m for m in out.messages if m.get_type() == "SET_ATTITUDE_TARGET"][-1]
    assert math.isfinite(sp.thrust) and sp.thrust == pytest.approx(Px4LinkParams().idle_throttle)


def test_command_conversion_thrust_curve_and_frd_rates():
    dut = Px4LinkLogic()
    dut.step(0.0, [heartbeat()], None)
    cmd = QuadrotorCommand(t=0.05, thrust_accel=G, body_rates=np.array([0.1, 0.2, 0.3]))
    out = dut.step(0.05, [], cmd)
    sp = [m for m in out.messages if m.get_type() == "SET_ATTITUDE_TARGET"][-1]
    assert sp.thrust == pytest.approx(0.5) and sp.time_boot_ms == 50
    assert (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == pytest.approx((0.1, -0.2, -0.3))
    for a in (0.0, 3.0, G, 15.0):
        assert dut.accel_for_throttle(dut.throttle_for_accel(a)) == pytest.approx(a)
    assert dut.throttle_for_accel(1e3) == 1.0 and dut.throttle_for_accel(-5.0) == 0.0
    with pytest.raises(ValueError):
        dut.request("fly to the moon")


def test_bench_px4_link_step_reports_percentiles():
    r = bench_px4_link_step(n=200)
    assert set(r) >= {"p50", "p99", "unit"} and 0 < r["p50"] <= r["p99"]


def test_the_setpoint_is_the_last_frame_of_a_step_that_also_sends_a_command():
    # the sim's emulator in lockstep reads a step's frames up to its setpoint; a command sent
    # after it would be read a physics step later or not, as the scheduler pleases
    dut = Px4LinkLogic()
    dut.step(0.0, [heartbeat()], None)
    dut.request("arm")
    out = dut.step(0.01, [heartbeat()], QuadrotorCommand(t=0.01, thrust_accel=G, body_rates=np.zeros(3)))
    types = [m.get_type() for m in out.messages]
    assert "COMMAND_LONG" in types and types[-1] == "SET_ATTITUDE_TARGET"
    assert types.count("SET_ATTITUDE_TARGET") == 1


def telemetry(ms: int) -> list:
    """One sample stamped ``ms`` (time_boot_ms): attitude and position, level at 1.5 m."""
    return [from_autopilot(mavlink.MAVLink_attitude_quaternion_message(ms, 1.0, 0, 0, 0, 0, 0, 0)),
            from_autopilot(mavlink.MAVLink_local_position_ned_message(ms, 0, 0, -1.5, 0, 0, 0))]


def test_the_state_names_the_command_the_autopilot_held_since_the_previous_sample():
    """A state reports the command of the setpoint sent in the step that received the previous
    sample (what the autopilot held over (previous sample, this one]); hover and idle name none."""
    dut = Px4LinkLogic()
    dut.step(0.0, [heartbeat()], None)

    def state(t, command_t=None, sample=True):
        cmd = QuadrotorCommand(command_t, G, np.zeros(3)) if command_t is not None else None
        out = dut.step(t, telemetry(round(t * 1000)) if sample else [], cmd)
        return out.state

    assert state(0.01).command_t is None  # nothing sent before the first sample
    assert state(0.02, 0.01).command_t is None  # (0.01, 0.02]: the idle setpoint of step 0.01
    assert state(0.03, 0.02).command_t == 0.01
    assert state(0.04, 0.03).command_t == 0.02
    assert state(0.05, 0.04, sample=False) is None  # the sample of 0.05 is late
    s = state(0.06, 0.05)
    assert s.t == 0.06 and s.command_t == 0.03  # the one sent after the sample of 0.04
    assert state(0.07, 0.05).command_t == 0.05
    assert state(0.08, 0.05).command_t == 0.05  # the same command resent: still the one held
    assert state(0.5, 0.05).command_t == 0.05  # now stale: this step sends the hover setpoint
    assert dut.status()["setpoint_source"] != "command"
    assert state(0.51, 0.05).command_t is None
    assert state(0.52, 0.51).command_t is None  # the MPC is back: held from this sample on
    assert state(0.53, 0.52).command_t == 0.51


def test_link_parameters_are_checked_and_set_by_path():
    from cabletow import params
    from cabletow.nodes.px4_link import Px4LinkNodeParams
    from cabletow.shells.px4_link import AUTOPILOT_TIME, clock_sets

    root = Px4LinkNodeParams()
    assert root.link.setpoint_min_rate_hz == 1.0 / root.period_s  # a setpoint at every step
    with pytest.raises(ValueError):
        Px4LinkParams(hover_throttle_bounds=(0.8, 0.2))
    with pytest.raises(params.ParamError):
        params.apply_sets(root, {"link.hover_throttle": "1.5"})
    tuned = params.apply_sets(root, {"link.telemetry_rate_hz": "50", **clock_sets("host", {})})
    assert tuned.link.telemetry_rate_hz == 50.0 and params.get(tuned, AUTOPILOT_TIME) is False
    assert params.tunable(root) == ("calibrate", "calibration_duration_s")
