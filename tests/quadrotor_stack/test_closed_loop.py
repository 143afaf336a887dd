"""The quadrotor stack (px4_link -> quadrotor_observer -> quadrotor_mpc) flying the sim plant.

One process (:class:`cabletow.sim.closed_loop.ClosedLoop`), MAVLink over loopback UDP to the
plant's PX4 emulator, the quadruped standing uncontrolled. Figures are printed (``-s``).
"""

from __future__ import annotations

import bisect
import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cabletow.nodes.px4_link import Px4LinkNodeParams
from cabletow.nodes.quadrotor_observer import QuadrotorObserverNodeParams
from cabletow.quadrotor.observer import QuadrotorObserverParams
from cabletow.runtime.node import to_utime
from cabletow.sim import scenarios as S

from .stack import (REAL_PX4, QuadrotorRun, StackConfig, SyntheticQuadruped, initial_truth, offset_override,
                    rms, taut_hover_target)

pytestmark = pytest.mark.parallel  # in-process (memq://, ephemeral ports): runs beside the rest

FREE_CABLE = {"cable.quadrotor.length": 5.0}
"""A cable too long to tighten anywhere near the start: the quadrotor flies free."""


@pytest.fixture(scope="module")
def hover_run():
    run = QuadrotorRun(StackConfig(overrides=FREE_CABLE))
    run.run(12.0)
    yield run
    run.close()


def test_takes_off_and_hovers(hover_run):
    run = hover_run
    assert run.phase() == "follow" and run.mpc.fallback == "no_quadruped_trajectory"
    start = initial_truth().quadrotor.p_world
    target = np.asarray(run.mpc._hold_point)
    # over the take-off point at the goal's flight height
    assert target == pytest.approx([start[0], start[1], run.mpc.goal.quadrotor_height_m], abs=1e-6)
    t_follow = min(c.utime / 1e6 for c in run.loop.log["QUADROTOR_COMMAND"] if c.source == 0)
    tt, P = run.quadrotor_track(8.0)
    hover_rms = rms(P - target)
    print(f"\nhover: first MPC command at t={t_follow:.2f} s, RMS error over [8, 12] s = {hover_rms * 1e3:.3g} mm")
    # measured 5.6e-8 m (2026-12-18): the emulated PX4 is noise-free (its telemetry is the truth),
    # so the bound is the measured value plus a margin for rounding across machines
    assert hover_rms <= 1e-5
    assert run.mpc.solve_failures == 0 and run.driver_counters("quadrotor_mpc").exceptions == 0
    # the MPC solved (source 0) at every tick in the air
    cmds = [c for c in run.loop.log["QUADROTOR_COMMAND"] if c.utime / 1e6 >= 6.0]
    assert len(cmds) == pytest.approx(600, abs=2) and all(c.source == 0 and c.request == 1 for c in cmds)


def test_px4_link_mode_sequence_heartbeat_stream_arm_offboard(hover_run):
    """Against the emulator: nothing is sent before the autopilot's first HEARTBEAT; then the
    setpoint stream starts; arm; OFFBOARD only after 1 s of stream; both acknowledged."""
    run = hover_run
    rx = [(t, m) for t, m in run.received]
    tx = [(t, m) for t, m in run.sent]
    t_hb = min(t for t, m in rx if m.get_type() == "HEARTBEAT")
    assert all(t >= t_hb for t, _ in tx)
    setpoints = [(t, m) for t, m in tx if m.get_type() == "SET_ATTITUDE_TARGET"]
    t_stream = setpoints[0][0]
    longs = [(t, m) for t, m in tx if m.get_type() == "COMMAND_LONG"]
    t_arm = min(t for t, m in longs if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1.0)
    t_offb = min(t for t, m in longs if m.command == mavlink.MAV_CMD_DO_SET_MODE and int(m.param2) == 6)
    acks = {int(m.command): int(m.result) for t, m in rx if m.get_type() == "COMMAND_ACK"}
    hb_after = [m for t, m in rx if m.get_type() == "HEARTBEAT" and t > t_offb + 1.0]
    print(f"\nmode sequence: first HEARTBEAT t={t_hb:.2f} s, stream from t={t_stream:.2f} s, arm sent "
          f"t={t_arm:.2f} s, OFFBOARD sent t={t_offb:.2f} s; ACKs {acks}")
    assert t_hb <= t_stream <= t_arm and t_offb >= t_stream + 1.0
    assert acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_ACCEPTED
    assert acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_ACCEPTED
    assert acks[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] == mavlink.MAV_RESULT_ACCEPTED
    assert hb_after and all(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for m in hb_after)
    assert all((m.custom_mode >> 16) & 0xFF == 6 for m in hb_after)
    # one SET_ATTITUDE_TARGET (rates + thrust) per 10 ms step, stamped with the step's time
    assert all(m.type_mask == 128 for _, m in setpoints)
    stamps = [m.time_boot_ms for _, m in setpoints]
    assert stamps == [int(round(t * 1000)) for t, _ in setpoints]
    assert stamps == list(range(stamps[0], stamps[-1] + 1, 10))
    assert run.link.last_output.status["command_denied"] == 0


def test_observer_sees_no_disturbance_in_free_hover(hover_run):
    est = [o for o in hover_run.loop.log["QUADROTOR_OBSERVER"] if o.utime / 1e6 >= 8.0]
    tau_2 = np.array([o.tau_2 for o in est])
    assert all(o.valid and o.enabled for o in est)
    print(f"\nfree hover: |tau_2| max = {np.max(np.linalg.norm(tau_2, axis=1)):.4f} m/s^2")
    assert np.max(np.linalg.norm(tau_2, axis=1)) < 1e-3  # measured < 5e-5 m/s^2 (noise-free telemetry)


def test_the_state_names_the_command_the_one_tick_rule_picks_in_lockstep(hover_run):
    """px4_link's record of the command the autopilot held over each state's interval is, in
    lockstep, exactly the one the observer's ``command_latency_s`` rule picks: taking it changes
    no output. Its latency (previous state's time - stamp) is one 10 ms tick throughout."""
    run = hover_run
    cmds = sorted(c.utime for c in run.loop.log["QUADROTOR_COMMAND"])
    prm = run.observer.params
    back = to_utime(0.5 * prm.period_s + prm.command_latency_s)
    states = run.loop.log["QUADROTOR_STATE"]
    pairs = [(a, b) for a, b in zip(states, states[1:]) if b.command_utime and b.seq == a.seq + 1]
    rule = [cmds[bisect.bisect_right(cmds, b.utime - back) - 1] for _, b in pairs]
    assert len(pairs) > 1000 and [b.command_utime for _, b in pairs] == rule
    assert {a.utime - b.command_utime for a, b in pairs} == {10_000}
    assert run.observer.stamped_command and run.observer.unmatched_command_stamps == 0


def test_taut_cable_hover_observer_matches_cable_pull():
    """Hover 5 cm beyond the cable's reach above the payload: the cable goes taut, the observer's
    tau_2 takes up the pull (the payload is lifted onto the line), the hover error stays small."""
    target, p_d = taut_hover_target(0.05)
    com = initial_truth().quadruped_com_world_m
    run = QuadrotorRun(StackConfig(overrides={"formation.offset": offset_override(p_d)},
                                   extra_nodes=(SyntheticQuadruped(com),)))
    try:
        run.run(15.0)
        mass = run.mpc.params.mpc.model.mass_kg
        tt, P = run.quadrotor_track(10.0)
        hover_rms = rms(P - target)
        est = {o.utime: np.asarray(o.tau_2) for o in run.loop.log["QUADROTOR_OBSERVER"]}
        err, truth, taut = [], [], []
        for g in run.truth():
            if g.utime / 1e6 < 10.0 or g.utime not in est:
                continue
            c = run.cable(g, "quadrotor")
            f = np.asarray(c.force_on_robot) / mass
            err.append(est[g.utime] - f)
            truth.append(f)
            taut.append(c.taut)
        rel = rms(np.array(err)) / rms(np.array(truth))
        pull = rms(np.array(truth))
        print(f"\ntaut cable: hover RMS over [10, 15] s = {hover_rms * 1e3:.2f} mm, cable pull/mass RMS = "
              f"{pull:.2f} m/s^2, observer relative RMS error = {rel * 100:.2f} %")
        assert all(taut) and pull > 2.0  # the cable really carries load
        assert hover_rms <= 0.003  # measured 1.47 mm
        assert rel <= 0.005        # measured 0.18 %
    finally:
        run.close()


@pytest.mark.slow  # 15-20 s of closed loop: in `make test`, not the quick subset
def test_observer_disabled_leaves_the_quadrotor_short_of_a_target_beyond_the_cable():
    """The ablation (``enabled=false``): estimates stay zero and the pull is not compensated."""
    target, p_d = taut_hover_target(0.05)
    com = initial_truth().quadruped_com_world_m
    run = QuadrotorRun(StackConfig(overrides={"formation.offset": offset_override(p_d)},
                                   observer=QuadrotorObserverNodeParams(observer=QuadrotorObserverParams(enabled=False)),
                                   extra_nodes=(SyntheticQuadruped(com),)))
    try:
        run.run(12.0)
        tt, P = run.quadrotor_track(9.0)
        off_rms = rms(P - target)
        est = [o for o in run.loop.log["QUADROTOR_OBSERVER"] if o.utime / 1e6 >= 9.0]
        assert all(not o.enabled and np.all(np.asarray(o.tau_2) == 0.0) for o in est)
        print(f"\ntaut cable, observer disabled: hover RMS over [9, 12] s = {off_rms * 1e3:.1f} mm")
        assert off_rms > 0.025  # held back by the cable: measured 50 mm (and 1.5 mm with the observer)
    finally:
        run.close()


def test_follows_a_moving_quadruped_in_formation():
    """A synthetic quadruped CoM moving at 0.3 m/s along +x from t = 8 s; p^d the scenario's."""
    com = initial_truth().quadruped_com_world_m
    quadruped = SyntheticQuadruped(com, velocity=(0.3, 0.0, 0.0), t_start=8.0)
    p_d = np.asarray(S.scenario("indoor").formation.offset)
    run = QuadrotorRun(StackConfig(overrides=FREE_CABLE, extra_nodes=(quadruped,)))
    try:
        run.run(15.0)
        tt, P = run.quadrotor_track(8.0)
        e = np.array([quadruped.com(t)[0] - p - p_d for t, p in zip(tt, P)])
        follow_rms = rms(e)
        moved = quadruped.com(tt[-1])[0][0] - com[0]
        print(f"\nfollowing at 0.3 m/s: formation RMS error over [8, 15] s = {follow_rms * 1e3:.2f} mm "
              f"(max {np.max(np.linalg.norm(e, axis=1)) * 1e3:.1f} mm), quadruped moved {moved:.2f} m")
        assert follow_rms <= 0.004 and moved > 2.0  # measured 1.57 mm
        assert run.mpc.fallback == "" and run.mpc.formation_error_m < 0.05
        # the exchanged trajectory is what the quadrotor then does (0.5 s ahead, within 5 cm)
        trajs = [m for m in run.loop.log["QUADROTOR_TRAJECTORY"] if 10.0 <= m.utime / 1e6 <= 14.0]
        assert trajs and all(m.robot == 1 and m.n == run.mpc.params.mpc.horizon_n + 1 for m in trajs)
        m = trajs[0]
        k = 10
        t_k = m.t0_utime / 1e6 + k * m.dt
        i = int(np.argmin(np.abs(tt - t_k)))
        assert np.linalg.norm(np.asarray(m.p[k]) - P[i]) < 0.05
    finally:
        run.close()


@pytest.mark.slow  # 15-20 s of closed loop: in `make test`, not the quick subset
def test_hover_throttle_calibration_then_stale_command_hover_and_land():
    """px4_link starts with a wrong hover throttle (0.45; the scenario's PX4 really hovers at
    ~0.535: motors 8 % short of the curve, the battery sagging, EKF2-like telemetry) and
    calibrates it in the first seconds of flight; then the MPC goes silent: hover setpoint at the
    calibrated throttle, AUTO.LAND after 2 s, landed and disarmed."""
    link = Px4LinkNodeParams(calibrate=True, calibration_duration_s=4.0,
                             link=dataclasses.replace(Px4LinkNodeParams().link, hover_throttle=0.45))
    run = QuadrotorRun(StackConfig(overrides={**FREE_CABLE, **REAL_PX4}, link=link))
    try:
        run.run(13.0)
        true_hover = run.loop.service.px4.logic.true_hover_throttle(run.t)
        h = run.link.logic.hover_throttle
        print(f"\ncalibration: hover throttle 0.450 -> {h:.4f} (truth {true_hover:.3f}) after "
              f"{run.link.calibrated_s:.1f} s of flight; calibrating={run.link.logic.calibrating}")
        assert abs(h - true_hover) < 0.01 and not run.link.logic.calibrating
        # the observer no longer sees a thrust deficit
        assert abs(run.observer.last.tau_2[2]) < 0.1

        # the MPC stops publishing
        run.mpc.step = lambda t, inbox: {}
        t_freeze = run.t
        z0 = run.loop.plant.quadrotor_truth().p_world[2]
        run.run(0.3)
        assert run.link.fallback == "hover_setpoint"
        st = run.link.last_output.status
        assert st["setpoint_source"] == "hover" and st["last_throttle"] == pytest.approx(h)
        vz0 = run.loop.plant.quadrotor_truth().v_world[2]
        run.run(1.6)
        z1 = run.loop.plant.quadrotor_truth().p_world[2]
        vz1 = run.loop.plant.quadrotor_truth().v_world[2]
        # the calibrated hover throttle holds it: its vertical speed (what the last, noisy, MPC
        # command left) changes by < 0.25 m/s in 1.6 s, a thrust error < 1.5 % with the tilt
        # the zero-rate hover drifts into (uncalibrated, 0.45: ~3 m/s); it sinks < 0.6 m
        assert st["land_requests"] == 0 and abs(vz1 - vz0) < 0.25 and abs(z1 - z0) < 0.6
        landed = run.run_until(lambda r: not r.link.last_output.status["armed"], 12.0)
        assert landed, run.link.last_output.status
        events = [(e.utime / 1e6, e.kind, e.detail) for e in run.loop.log["FAULT_EVENT"] if e.process == "px4_link"]
        print(f"stale command at t={t_freeze:.2f} s: altitude change during 1.9 s of hover setpoints = "
              f"{(z1 - z0) * 100:.1f} cm; px4_link events: {events}")
        kinds = [(k, d.split(":")[0]) for _, k, d in events]
        assert kinds[:2] == [("fallback", "hover_setpoint"), ("recovered", "left hover_setpoint")]
        assert ("fallback", "land_request") in kinds
        t_hover = next(t for t, k, d in events if d.startswith("hover_setpoint"))
        t_land = next(t for t, k, d in events if d.startswith("land_request"))
        assert 0.1 <= t_hover - t_freeze <= 0.13 and 2.0 <= t_land - t_freeze <= 2.05
        assert run.loop.service.px4.logic.mode_name == "AUTO.LAND"
        assert run.loop.plant.quadrotor_truth().p_world[2] < 0.06
    finally:
        run.close()


def test_mavlink_silence_is_detected_and_px4_failsafe_ends_the_flight():
    run = QuadrotorRun(StackConfig(overrides=FREE_CABLE))
    try:
        run.run(8.5)
        assert run.phase() == "follow" and run.link.last_output.status["link_ok"]
        t_cut = run.t
        t_hb = max(t for t, m in run.received if m.get_type() == "HEARTBEAT")
        run.block_mavlink(1.5)
        n_states = len(run.loop.log["QUADROTOR_STATE"])
        assert run.run_until(lambda r: r.link.fallback == "link_lost", 1.5, chunk_s=0.01)
        t_detect = next(e.utime / 1e6 for e in run.loop.log["FAULT_EVENT"]
                        if e.process == "px4_link" and e.detail.startswith("link_lost"))
        run.run(0.3)
        # no telemetry, no state; the MPC holds on with the shifted solution, then hover
        assert len(run.loop.log["QUADROTOR_STATE"]) == n_states
        assert run.mpc.fallback in ("shifted_solution", "hover_command")
        run.run(t_cut + 1.5 - run.t + 0.05)
        assert run.link.last_output.status["link_ok"] and run.link.fallback != "link_lost"
        mode = run.loop.service.px4.logic.mode_name
        print(f"\nMAVLink silent over [{t_cut:.2f}, {t_cut + 1.5:.2f}] s: last HEARTBEAT at t={t_hb:.2f} s, "
              f"link loss detected at t={t_detect:.2f} s; PX4 mode after the outage: {mode}")
        assert 1.0 < t_detect - t_hb <= 1.02
        # PX4 lost offboard for > 1 s: failsafe HOLD; the mission never re-takes it: it lands
        assert run.loop.service.px4.logic.counters["failsafes"] >= 1 and mode in ("AUTO.LOITER", "AUTO.LAND")
        assert run.run_until(lambda r: r.phase() == "landed", 3.0)
        assert run.run_until(lambda r: r.loop.service.px4.logic.mode_name == "AUTO.LAND", 3.0)
        recovered = [e for e in run.loop.log["FAULT_EVENT"] if e.process == "px4_link" and e.kind == "recovered"]
        assert recovered and recovered[0].detail.startswith("left link_lost")
    finally:
        run.close()


def test_observer_and_mpc_replay_from_the_log(tmp_path):
    """A recorded run (take-off, hover beside a synthetic quadruped) replays message for message."""
    from cabletow.replay import replay
    log = str(tmp_path / "quadrotor.mcap")
    com = initial_truth().quadruped_com_world_m
    run = QuadrotorRun(StackConfig(overrides=FREE_CABLE, record=log,
                                   extra_nodes=(SyntheticQuadruped(com, velocity=(0.3, 0.0, 0.0), t_start=6.0),)))
    try:
        run.run(8.0)
    finally:
        run.close()
    results = {r.node: r for r in replay(log, ["quadrotor_observer", "quadrotor_mpc"])}
    for name, r in results.items():
        print(f"\nreplay {name}: {r.steps} steps, {r.compared} messages compared, "
              f"{'OK' if r.ok else r.mismatches[0]}")
    assert all(r.ok for r in results.values()), [str(m) for r in results.values() for m in r.mismatches[:1]]
    assert results["quadrotor_mpc"].steps >= 790
