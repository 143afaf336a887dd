"""The three quadrotor nodes on hand-made inboxes: nominal steps and each declared safe behaviour."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cabletow import codec, msgs, nodes
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.nodes.px4_link import Px4LinkNode, Px4LinkNodeParams
from cabletow.nodes.quadrotor_mpc import QuadrotorMpcNode, QuadrotorMpcNodeParams
from cabletow.nodes.quadrotor_observer import QuadrotorObserverNode, QuadrotorObserverNodeParams
from cabletow.quadrotor.observer import QuadrotorObserverParams
from cabletow.quadrotor.mpc import QuadrotorMpcParams
from cabletow.quadrotor.px4_protocol import MODE_OFFBOARD, encode_custom_mode, mavlink_codec, parse_frames
from cabletow.runtime import wire
from cabletow.runtime.node import Inbox, to_utime
from cabletow.params import apply_sets
from cabletow.types import MissionGoal, Obstacle, PredictedTrajectory, QuadrotorCommand, QuadrotorState

G = GRAVITY_M_S2
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def state_msg(t, p=(0.0, 0.0, 1.5), v=(0.0, 0.0, 0.0), armed=True, offboard=True, landed=False, command_t=None):
    return codec.quadrotor_state_to_msg(QuadrotorState(t, np.array(p, float), np.array(v, float), LEVEL,
                                                       np.zeros(3), armed, offboard, landed, command_t))


def command_msg(t, a=G, rates=(0.0, 0.0, 0.0), request=1, source=0):
    return codec.quadrotor_command_to_msg(QuadrotorCommand(t, a, np.array(rates, float)), request, source)


def observer_msg(t, tau_2=(0.0, 0.0, 0.0)):
    from cabletow.quadrotor.observer import ObserverEstimate
    return codec.quadrotor_observer_to_msg(ObserverEstimate(t, np.zeros(3), np.array(tau_2, float), np.zeros(3),
                                                            np.zeros(3), True), True)


def mpc_inbox(t, state, **channels):
    """An MPC inbox at t: the state, a valid zero observer estimate, and ``channels``."""
    return inbox(QUADROTOR_STATE=state, QUADROTOR_OBSERVER=observer_msg(t), **channels)


def inbox(**channels):
    every = {c: ([m] if m is not None else []) for c, m in channels.items()}
    return Inbox(channels, {}, every)


def kinds(out):
    return [(e.kind, e.detail.split(":")[0]) for e in out.get("FAULT_EVENT", [])]


# ------------------------------------------------------------------------------- registry
@pytest.mark.parametrize("name", ["quadrotor_observer", "quadrotor_mpc", "px4_link"])
def test_registry_builds_and_steps_on_nothing(name):
    dut = nodes.build(name)
    assert dut.name == name and dut.period_s == pytest.approx(0.01)
    params = dataclasses.asdict(dut.params)
    rebuilt = nodes.build(name, params)  # from a log's parameters
    assert dataclasses.asdict(rebuilt.params) == params
    for k in range(3):
        out = dut.step(0.01 * k, Inbox({}, {}))
        for value in out.values():
            for m in value if isinstance(value, list) else [value]:
                assert wire.is_finite(m)
    assert all(isinstance(v, float) for v in dut.status_values().values())  # the driver drops non-finite


def test_observer_params_take_the_launcher_keys():
    p = apply_sets(QuadrotorObserverNodeParams(), {"observer.enabled": "false", "observer.epsilon": "0.02"})
    assert p.observer.enabled is False and p.observer.epsilon == 0.02
    dut = QuadrotorObserverNode(p)
    assert dut.param_bounds("observer.epsilon") == (1e-3, 1.0)
    dut.set_param("observer.epsilon", 0.1)
    assert dut.observer.params.epsilon == 0.1


# ------------------------------------------------------------------------------- observer
def test_observer_estimates_a_pull_then_holds_it_when_the_state_goes_stale():
    dut = QuadrotorObserverNode()
    pull = np.array([0.0, 0.5, -2.0])  # m/s^2, the true disturbance
    p, v = np.array([0.0, 0.0, 1.5]), np.zeros(3)
    cmds = {}
    for k in range(300):
        t = 0.01 * k
        cmds[k] = command_msg(t, a=G)
        cmd = cmds.get(k - 1)
        out = dut.step(t, inbox(QUADROTOR_STATE=state_msg(t, p, v), QUADROTOR_COMMAND=cmd))
        acc = pull  # a = g, level: the nominal model cancels gravity
        p, v = p + v * 0.01 + 0.5 * acc * 1e-4, v + acc * 0.01
    est = out["QUADROTOR_OBSERVER"]
    assert est.valid and est.enabled and dut.fallback == ""
    assert np.allclose(est.tau_2, pull, atol=0.02)
    held = list(est.tau_2)
    out = dut.step(3.0, inbox(QUADROTOR_STATE=None, QUADROTOR_COMMAND=None))
    m = out["QUADROTOR_OBSERVER"]
    assert dut.fallback == "hold_estimate" and not m.valid and list(m.tau_2) == held
    assert kinds(out) == [("fallback", "hold_estimate")]
    out = dut.step(3.01, inbox(QUADROTOR_STATE=state_msg(3.01, p, v), QUADROTOR_COMMAND=command_msg(3.0)))
    assert out["QUADROTOR_OBSERVER"].valid and ("recovered", "left hold_estimate") in kinds(out)


def test_observer_without_a_command_assumes_hover_thrust_and_says_so():
    dut = QuadrotorObserverNode()
    for k in range(5):
        out = dut.step(0.01 * k, inbox(QUADROTOR_STATE=state_msg(0.01 * k), QUADROTOR_COMMAND=None))
    assert dut.fallback == "no_command" and dut.applied_thrust == pytest.approx(G)
    assert not out["QUADROTOR_OBSERVER"].valid
    assert np.allclose(out["QUADROTOR_OBSERVER"].tau_2, 0.0, atol=1e-9)


def test_observer_uses_the_command_the_autopilot_applied():
    """Without px4_link's record (the fallback rule): px4_link forwards a command one tick late,
    so for the interval ending at t the thrust is the command stamped t - 20 ms."""
    dut = QuadrotorObserverNode()
    dut._remember_commands(Inbox({}, {}, {"QUADROTOR_COMMAND": [command_msg(0.01 * k, a=10.0 + k) for k in range(5)]}))
    assert dut.applied_thrust_accel(0.04, 0.01) == 12.0  # stamped 0.02
    assert dut.applied_thrust_accel(0.01, 0.01) is None


def test_observer_takes_the_command_the_state_names():
    """The state's stamp (the command px4_link forwarded and the autopilot held) decides a^q,
    whatever the delay; a state naming none falls back to the ``command_latency_s`` rule, and so
    does one naming a command the history lacks (counted)."""
    dut = QuadrotorObserverNode()
    dut._remember_commands(Inbox({}, {}, {"QUADROTOR_COMMAND": [command_msg(0.01 * k, a=10.0 + k) for k in range(10)]}))
    dut.step(0.10, inbox(QUADROTOR_STATE=state_msg(0.10, command_t=0.05), QUADROTOR_COMMAND=None))
    assert dut.applied_thrust == 15.0 and dut.stamped_command  # the rule would take 0.08's 18
    assert dut.fallback == ""
    dut.step(0.11, inbox(QUADROTOR_STATE=state_msg(0.11), QUADROTOR_COMMAND=None))
    assert dut.applied_thrust == 19.0 and not dut.stamped_command  # 0.09 <= 0.11 - 5 ms - 10 ms
    dut.step(0.12, inbox(QUADROTOR_STATE=state_msg(0.12, command_t=0.055), QUADROTOR_COMMAND=None))
    assert dut.applied_thrust == 19.0 and not dut.stamped_command
    values = dut.status_values()
    assert values["unmatched_command_stamps"] == 1.0 and values["stamped_command"] == 0.0
    assert dut.applied_thrust_accel(0.5, 0.01, 0.09) is None  # named, but older than command_max_age_s


def test_observer_is_reset_on_the_ground_and_disabled_holds_zero():
    dut = QuadrotorObserverNode()
    out = dut.step(0.0, inbox(QUADROTOR_STATE=state_msg(0.0, p=(0, 0, 0.03), landed=True, armed=False),
                              QUADROTOR_COMMAND=command_msg(0.0, a=0.0)))
    m = out["QUADROTOR_OBSERVER"]
    assert m.valid and list(m.tau_2) == [0.0, 0.0, 0.0] and dut.fallback == ""
    off = QuadrotorObserverNode(QuadrotorObserverNodeParams(observer=QuadrotorObserverParams(enabled=False)))
    for k in range(50):
        out = off.step(0.01 * k, inbox(QUADROTOR_STATE=state_msg(0.01 * k, v=(0, 0, -0.1 * k)),
                                       QUADROTOR_COMMAND=command_msg(0.01 * k - 0.01)))
    m = out["QUADROTOR_OBSERVER"]
    assert not m.enabled and list(m.tau_1) == [0.0] * 3 and list(m.tau_2) == [0.0] * 3


# ------------------------------------------------------------------------------- MPC
GOAL_GO = codec.mission_goal_to_msg(MissionGoal(0.0, np.array([3.0, 0.0, 0.0]), 0.3, np.array([0.6, 0.0, -1.4]),
                                                1.4, 1))


def fly_to_follow(dut: QuadrotorMpcNode, t_end: float = 0.5, traj=None):
    """Drive the mission IDLE -> TAKEOFF -> FOLLOW with hand-made states at the targets."""
    out = dut.step(0.0, mpc_inbox(0.0, state_msg(0.0, (0, 0, 0.03), armed=False, offboard=False,
                                                        landed=True), MISSION_GOAL=GOAL_GO))
    assert dut.phase.value == "idle" and out["QUADROTOR_COMMAND"].request == 1
    assert out["QUADROTOR_COMMAND"].source == 2 and out["QUADROTOR_COMMAND"].thrust_accel == 0.0
    out = dut.step(0.01, mpc_inbox(0.01, state_msg(0.01, (0, 0, 0.03), landed=True)))
    assert dut.phase.value == "takeoff" and out["QUADROTOR_COMMAND"].source == 0
    assert out["QUADROTOR_COMMAND"].thrust_accel > G  # climbs
    t = 0.02
    while t < t_end:
        out = dut.step(t, mpc_inbox(t, state_msg(t, (0, 0, 1.4)), QUADRUPED_TRAJECTORY=traj(t) if traj else None))
        t = round(t + 0.01, 6)
    assert dut.phase.value == "follow"
    return out, t


def test_mpc_mission_takes_off_to_the_goal_height_and_hovers_without_a_quadruped():
    dut = QuadrotorMpcNode()
    out, t = fly_to_follow(dut)
    assert dut.fallback == "no_quadruped_trajectory" and np.allclose(dut._hold_point, [0, 0, 1.4])
    c = out["QUADROTOR_COMMAND"]
    assert c.source == 0 and c.request == 1 and c.thrust_accel == pytest.approx(G, abs=0.05)
    tr = out["QUADROTOR_TRAJECTORY"]
    assert tr.robot == 1 and tr.n == dut.params.mpc.horizon_n + 1
    assert np.allclose(np.asarray(tr.p), [0, 0, 1.4], atol=0.01)
    assert all(np.isfinite(v) for v in dut.status_values().values())
    assert dut.status_values()["mission_phase"] == 2.0 and "formation_error_m" not in dut.status_values()


def walker(t0_shift=0.0, v=(0.3, 0.0, 0.0), p0=(1.0, 0.0, 0.3)):
    def fn(t):
        t0 = t - 0.03 - t0_shift
        ts = t0 + 0.03 * np.arange(16)
        P = np.array(p0) + np.outer(ts, v)
        return codec.trajectory_to_msg(PredictedTrajectory(t0, 0.03, P, np.tile(v, (16, 1))), robot=0)
    return fn


def test_mpc_forms_up_on_a_ramp_then_extrapolates_then_holds_a_late_trajectory():
    dut = QuadrotorMpcNode()
    out, t = fly_to_follow(dut, traj=walker())
    assert dut.fallback == "" and dut._formation_active
    # the ramp: the reference starts at the quadrotor, not at the formation point (1 m away)
    assert dut.formation_error_m > 0.5
    assert np.linalg.norm(dut._form_up_offset) > 0.5
    assert np.linalg.norm(dut._form_up_offset_at(dut._form_up_t0 + 1.0)) == pytest.approx(
        np.linalg.norm(dut._form_up_offset) - 0.4, abs=1e-9)
    # the quadruped MPC falls silent: its last trajectory is extrapolated, then given up
    last = walker()(t)
    traj_t0 = last.t0_utime / 1e6
    for k in range(1, 60):
        tk = round(t + 0.01 * k, 6)
        out = dut.step(tk, mpc_inbox(tk, state_msg(tk, (0, 0, 1.4)), QUADRUPED_TRAJECTORY=last))
        age = tk - traj_t0
        if age > 0.1 and age <= 0.5:
            assert dut.fallback == "extrapolate_trajectory", (tk, age)
        if age > 0.5:
            assert dut.fallback == "hold_formation_point"
            break
    assert out["QUADROTOR_COMMAND"].source == 0
    assert ("fallback", "hold_formation_point") in kinds(out)


def test_mpc_falls_back_to_the_shifted_solution_then_hover_without_state():
    dut = QuadrotorMpcNode()
    out, t = fly_to_follow(dut)
    first = dut.step(t, mpc_inbox(t, None))
    c = first["QUADROTOR_COMMAND"]
    assert dut.fallback == "shifted_solution" and c.source == 1 and c.request == 1
    assert ("fallback", "shifted_solution") in kinds(first)
    for k in range(1, 80):
        out = dut.step(t + 0.01 * k, mpc_inbox(t + 0.01 * k, None))
    c = out["QUADROTOR_COMMAND"]
    assert dut.fallback == "hover_command" and c.source == 2 and c.thrust_accel == pytest.approx(G)
    assert list(c.body_rates) == [0.0, 0.0, 0.0]
    out = dut.step(t + 0.8, mpc_inbox(t + 0.8, state_msg(t + 0.8, (0, 0, 1.4))))
    assert out["QUADROTOR_COMMAND"].source == 0 and ("recovered", "left hover_command") in kinds(out)


def test_mpc_failed_solve_is_replaced_by_the_hover_command():
    dut = QuadrotorMpcNode(QuadrotorMpcNodeParams(mpc=QuadrotorMpcParams(osqp_max_iter=1)))
    dut.step(0.0, mpc_inbox(0.0, state_msg(0.0, (0, 0, 0.03), armed=False, offboard=False, landed=True),
                        MISSION_GOAL=GOAL_GO))
    out = dut.step(0.01, mpc_inbox(0.01, state_msg(0.01, (0, 0, 0.03), landed=True)))
    c = out["QUADROTOR_COMMAND"]
    assert dut.phase.value == "takeoff" and dut.solve_failures == 1
    assert dut.fallback.startswith("hover_command") and c.source == 2
    assert any(e.detail.startswith("hover_command: solve failed") for e in out["FAULT_EVENT"])


def test_mpc_lands_on_phase_2_and_asks_px4_to_land_once_down():
    dut = QuadrotorMpcNode()
    out, t = fly_to_follow(dut)
    stop = codec.mission_goal_to_msg(MissionGoal(t, np.array([3.0, 0, 0]), 0.3, np.array([0.6, 0, -1.4]), 1.4, 2))
    out = dut.step(t, mpc_inbox(t, state_msg(t, (0, 0, 1.4)), MISSION_GOAL=stop))
    assert dut.phase.value == "land" and out["QUADROTOR_COMMAND"].thrust_accel < G
    out = dut.step(t + 0.01, mpc_inbox(t + 0.01, state_msg(t + 0.01, (0, 0, 0.03), landed=True)))
    assert dut.phase.value == "landed" and out["QUADROTOR_COMMAND"].request == 2


def test_mpc_lands_when_the_quadruped_stopped_after_towing():
    prm = QuadrotorMpcNodeParams(stop_hold_s=0.5, min_travel_m=0.2)
    dut = QuadrotorMpcNode(prm)
    out, t = fly_to_follow(dut, traj=walker())
    moving = walker()
    for k in range(100):  # 1 s at 0.3 m/s
        tk = round(t + 0.01 * k, 6)
        dut.step(tk, mpc_inbox(tk, state_msg(tk, (0, 0, 1.4)), QUADRUPED_TRAJECTORY=moving(tk)))
    assert dut.phase.value == "follow" and not dut.arrived
    t = round(t + 1.0, 6)
    p_end = (1.0 + 0.3 * t, 0.0, 0.3)
    stopped = walker(v=(0.0, 0.0, 0.0), p0=p_end)
    for k in range(70):
        tk = round(t + 0.01 * k, 6)
        dut.step(tk, mpc_inbox(tk, state_msg(tk, (0, 0, 1.4)), QUADRUPED_TRAJECTORY=stopped(tk)))
    assert dut.arrived and dut.phase.value == "land"


def test_mpc_delay_compensation_predicts_with_the_last_command():
    dut = QuadrotorMpcNode()
    dut.last_command = QuadrotorCommand(0.0, G + 2.0, np.zeros(3))
    s = QuadrotorState(0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), LEVEL)
    x = dut.predict(s, 0.01, None)
    assert x.t == pytest.approx(0.01)
    assert x.p_world == pytest.approx([0.01, 0.0, 1.0 + 0.5 * 2.0 * 1e-4])
    assert x.v_world == pytest.approx([1.0, 0.0, 0.02])


# ------------------------------------------------------------------------------- px4_link
_ENC = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def _stamp(m):
    m.pack(_ENC)
    return m


def autopilot(t, armed=True, mode=MODE_OFFBOARD, in_air=True, heartbeat=True):
    ms = int(round(t * 1000))
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    out = []
    if heartbeat:
        out.append(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                                     encode_custom_mode(*mode), mavlink.MAV_STATE_ACTIVE, 3))
        out.append(mavlink.MAVLink_extended_sys_state_message(
            0, mavlink.MAV_LANDED_STATE_IN_AIR if in_air else mavlink.MAV_LANDED_STATE_ON_GROUND))
    out += [mavlink.MAVLink_attitude_quaternion_message(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            mavlink.MAVLink_local_position_ned_message(ms, 1.0, 2.0, -1.5, 0.1, 0.0, 0.0)]
    return [_stamp(m) for m in out]


def sent(out) -> list:
    """The frames of a step's PX4_MAVLINK_TX, parsed back (the node packs its own frames)."""
    tx = out.get("PX4_MAVLINK_TX")
    return [] if tx is None else parse_frames(mavlink_codec(1, 1), bytes(tx.data))[0]


def received(mav) -> list:
    """PX4_MAVLINK_RX as the shell hands it over: the frames of ``mav``."""
    if not mav:
        return []
    m = msgs.mavlink_frames_t()
    m.data = b"".join(x.get_msgbuf() for x in mav)
    m.n_bytes, m.n_frames = len(m.data), len(mav)
    return [m]


def link_step(dut, t, command=None, mav=()):
    out = dut.step(t, Inbox({"QUADROTOR_COMMAND": command}, {}, {"PX4_MAVLINK_RX": received(list(mav))}))
    return out, sent(out)


def test_px4_link_sends_nothing_before_a_heartbeat_then_streams_stamped_setpoints():
    dut = Px4LinkNode()
    for k in range(5):  # telemetry without any HEARTBEAT: not our autopilot yet
        out, tx = link_step(dut, 0.01 * k, command_msg(0.01 * k - 0.01), autopilot(0.01 * k, heartbeat=False))
        assert tx == [] and "QUADROTOR_STATE" not in out
    out, tx = link_step(dut, 0.05, command_msg(0.04, a=G, rates=(0.1, 0.0, 0.0)), autopilot(0.05))
    sp = [m for m in tx if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(sp) == 1 and sp[0].time_boot_ms == 50 and sp[0].type_mask == 128
    assert sp[0].thrust == pytest.approx(dut.logic.hover_throttle) and sp[0].body_roll_rate == pytest.approx(0.1)
    assert any(m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL for m in tx)
    st = out["QUADROTOR_STATE"]
    assert st.utime == to_utime(0.05) and list(st.p) == pytest.approx([2.0, 1.0, 1.5])  # NED -> ENU
    assert st.armed and st.offboard and not st.landed and st.px4_main_mode == 6
    assert dut.fallback == ""


def test_px4_link_stale_command_hover_then_land_request_then_link_loss():
    dut = Px4LinkNode()
    t = 0.0
    for k in range(20):
        t = round(0.01 * k, 6)
        link_step(dut, t, command_msg(t - 0.01), autopilot(t, heartbeat=(k % 10 == 0)))
    events, sent = [], []
    # the MPC's last command was stamped t - 0.01; it is stale 0.1 s later
    last_cmd = command_msg(t - 0.01, a=G + 1.0)
    for k in range(1, 260):
        tk = round(t + 0.01 * k, 6)
        out, tx = link_step(dut, tk, last_cmd, autopilot(tk, heartbeat=(k % 10 == 0)))
        events += kinds(out)
        sent += tx
        if k == 5:
            assert dut.fallback == ""
        if k == 15:
            assert dut.fallback == "hover_setpoint"
            sp = [m for m in tx if m.get_type() == "SET_ATTITUDE_TARGET"][0]
            assert sp.thrust == pytest.approx(dut.logic.hover_throttle) and sp.body_pitch_rate == 0.0
    assert dut.fallback == "land_request"
    assert events == [("fallback", "hover_setpoint"), ("recovered", "left hover_setpoint"), ("fallback", "land_request")]
    land = [m for m in sent if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert land and (int(land[0].param2), int(land[0].param3)) == (4, 6)  # AUTO.LAND, once per episode
    assert dut.logic.status()["land_requests"] == 1
    # now the autopilot goes silent: link lost 1 s after its last heartbeat
    t_last_hb = round(t + 0.01 * 250, 6)
    tk = round(t + 0.01 * 259, 6)
    while tk < t_last_hb + 1.05:
        tk = round(tk + 0.01, 6)
        out, _ = link_step(dut, tk, None, [])
        events += kinds(out)
    assert dut.fallback == "link_lost" and ("fallback", "link_lost") in events


def test_px4_link_state_carries_the_stamp_of_the_command_it_forwarded():
    """QUADROTOR_STATE.command_utime: the command px4_link forwarded after the previous sample
    (in lockstep the MPC's command of two ticks before); 0 before any command and on hover."""
    dut = Px4LinkNode()
    stamps = []
    for k in range(6):
        t = round(1.0 + 0.01 * k, 6)
        out, _ = link_step(dut, t, command_msg(t - 0.01) if k else None, autopilot(t))
        stamps.append(out["QUADROTOR_STATE"].command_utime)
    assert stamps == [0, 0] + [to_utime(1.0 + 0.01 * k) for k in range(4)]
    out, _ = link_step(dut, 1.5, command_msg(1.04), autopilot(1.5))  # stale: the hover setpoint
    assert dut.fallback == "hover_setpoint" and out["QUADROTOR_STATE"].command_utime == to_utime(1.04)
    out, _ = link_step(dut, 1.51, command_msg(1.04), autopilot(1.51))
    assert out["QUADROTOR_STATE"].command_utime == 0


def test_px4_link_maps_requests_to_commands():
    dut = Px4LinkNode()
    _, tx = link_step(dut, 0.0, command_msg(0.0, request=1), autopilot(0.0, armed=False, mode=(3, 0), in_air=False))
    arm = [m for m in tx if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(arm) == 1 and arm[0].param1 == 1.0
    _, tx = link_step(dut, 0.01, command_msg(0.01, request=2), autopilot(0.01, armed=True, in_air=True))
    mode = [m for m in tx if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert len(mode) == 1 and (int(mode[0].param2), int(mode[0].param3)) == (4, 6)  # AUTO.LAND
    # a dead MPC's request is not acted on
    dut2 = Px4LinkNode()
    _, tx = link_step(dut2, 1.0, command_msg(0.5, request=1), autopilot(1.0, armed=False, mode=(3, 0), in_air=False))
    assert not [m for m in tx if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]


def test_px4_link_calibrate_is_tunable_live():
    assert Px4LinkNode().logic.calibrating  # on by default: no thrust curve is exact
    dut = Px4LinkNode(Px4LinkNodeParams(calibrate=False))
    assert not dut.logic.calibrating
    dut.set_param("calibrate", 1.0)
    assert dut.params.calibrate is True and dut.logic.calibrating
    dut.set_param("calibrate", 0.0)
    assert not dut.logic.calibrating


def test_px4_link_safe_output_sends_a_hover_setpoint():
    dut = Px4LinkNode()
    link_step(dut, 0.0, command_msg(0.0), autopilot(0.0))
    out = dut.safe_output(0.01, "boom")
    tx = sent(out)
    sp = [m for m in tx if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert sp and sp[0].time_boot_ms == 10 and dut.fallback == "hover_setpoint"
    assert out["FAULT_EVENT"][0].kind == "fallback"
    assert isinstance(out["FAULT_EVENT"][0], msgs.fault_event_t)


def test_px4_link_reports_a_denied_command():
    dut = Px4LinkNode()
    link_step(dut, 0.0, command_msg(0.0, request=1), autopilot(0.0, armed=False, mode=(3, 0), in_air=False))
    ack = _stamp(mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                     mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191))
    text = _stamp(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, b"Arming denied: vehicle tilted"))
    out, _ = link_step(dut, 0.01, command_msg(0.01, request=1), [ack, text])
    ev = out["FAULT_EVENT"]
    assert len(ev) == 1 and ev[0].kind == "detected" and "denied" in ev[0].detail and "tilted" in ev[0].detail
    out, _ = link_step(dut, 0.02, command_msg(0.02, request=1), [])
    assert "FAULT_EVENT" not in out


def test_mpc_drops_obstacles_that_are_the_quadrotor_itself():
    """The quadruped's lidar sees the quadrotor and its map remembers it for a while: an
    obstacle on the quadrotor's own recent path is not avoided; a real one is."""
    dut = QuadrotorMpcNode()
    out, t = fly_to_follow(dut)
    ghost = codec.obstacles_to_msg(t, [Obstacle(np.array([0.05, 0.0, 1.3]), 0.12),   # itself
                                       Obstacle(np.array([0.0, 2.0, 1.0]), 0.3)])   # a real one
    dut.step(t, mpc_inbox(t, state_msg(t, (0, 0, 1.4)), OBSTACLES=ghost))
    assert len(dut.obstacles) == 1 and dut.obstacles[0].center_world[1] == 2.0
    assert dut.status_values()["obstacles_self_filtered"] == 1.0


def test_observer_keeps_its_valid_estimate_through_a_lost_state_sample():
    """A state lost on the way leaves last tick's sample in the inbox: nothing new to observe,
    but the estimate still stands (valid), so the MPC does not drop to the nominal model."""
    dut = QuadrotorObserverNode()
    for k in range(50):
        t = 0.01 * k
        out = dut.step(t, inbox(QUADROTOR_STATE=state_msg(t), QUADROTOR_COMMAND=command_msg(t - 0.01)))
    before = out["QUADROTOR_OBSERVER"]
    out = dut.step(0.5, inbox(QUADROTOR_STATE=state_msg(0.49), QUADROTOR_COMMAND=command_msg(0.49)))
    m = out["QUADROTOR_OBSERVER"]
    assert m.valid and dut.fallback == "" and list(m.tau_2) == list(before.tau_2)
    assert "FAULT_EVENT" not in out
