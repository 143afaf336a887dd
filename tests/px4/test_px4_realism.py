"""The emulated PX4 is imperfect as a real one is: EKF2-like telemetry errors, the true specific
force on HIGHRES_IMU, motors that fall short of px4_link's thrust curve and sag with the
battery; px4_link's hover-throttle calibration finds the true hover throttle and pauses while a
cable pulls."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cabletow import frames
from cabletow.math import so3
from cabletow.models.quadrotor import DEFAULT as QUADROTOR
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.quadrotor.px4_link import Px4LinkLogic
from cabletow.quadrotor.px4_link_params import Px4LinkParams
from cabletow.sim import scenarios as S
from cabletow.sim.px4_emulator_estimator import GPS, VISION, EstimatorErrorParams, TelemetryErrors
from cabletow.sim.px4_emulator_params import Px4EmulatorParams
from cabletow.types import QuadrotorState

from .harness import EmulatorRig, LinkRig
from .test_px4_link import altitude_hold, fly

G = GRAVITY_M_S2
M = QUADROTOR.mass_kg
QUIET = EstimatorErrorParams(position_noise_m=(0.0,) * 3, velocity_noise_m_s=(0.0,) * 3,
                             attitude_noise_rad=(0.0,) * 3, position_drift_m_sqrt_s=(0.0,) * 3,
                             attitude_drift_rad_sqrt_s=(0.0,) * 3, latency_s=0.0, attitude_latency_s=0.0)


def still(t: float, p=(0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), yaw: float = 0.0) -> QuadrotorState:
    return QuadrotorState(t=t, p_world=np.array(p, dtype=float), v_world=np.array(v, dtype=float),
                          quat_wxyz=so3.euler_zyx_to_quat((0.0, 0.0, yaw)), omega_body=np.zeros(3))


def errors_over(params: EstimatorErrorParams, duration_s: float, dt_s: float = 0.01, seed: int = 3):
    """Estimate minus truth (position [m], attitude rotation vector [rad]) of a still body."""
    dut = TelemetryErrors(params, np.random.default_rng(seed))
    dp, da = [], []
    for k in range(int(round(duration_s / dt_s))):
        t = k * dt_s
        dut.observe(t, still(t))
        e = dut.estimate(t)
        dp.append(e.p_world - [0.0, 0.0, 1.0])
        da.append(so3.Log(so3.quat_to_rot(e.quat_wxyz)))  # truth: level, yaw 0
    return np.array(dp), np.array(da)


# ------------------------------------------------------------------ telemetry errors
def test_noise_has_the_std_and_correlation_time_of_its_parameters():
    params = dataclasses.replace(QUIET, position_noise_m=(0.02, 0.05, 0.1), attitude_noise_rad=(0.01, 0.01, 0.02),
                                 noise_time_constant_s=0.25)
    dp, da = errors_over(params, 300.0)
    assert dp.std(axis=0) == pytest.approx([0.02, 0.05, 0.1], rel=0.1)
    assert da.std(axis=0) == pytest.approx([0.01, 0.01, 0.02], rel=0.1)
    # smoothed Gauss-Markov: autocorrelation (1 + s/tau) exp(-s/tau), 2/e at s = tau, and
    # smooth from sample to sample (a position error that jumps would be a velocity error)
    x = dp[:, 2] / dp[:, 2].std()
    lag = 25  # 0.25 s at 100 Hz
    assert np.mean(x[:-lag] * x[lag:]) == pytest.approx(2.0 / math.e, abs=0.12)
    assert np.mean(x[:-1] * x[1:]) > 0.995
    # its rate of change: std sigma / tau (0.4 m/s here; a raw Gauss-Markov's would be 2.8 m/s)
    assert float(np.sqrt(np.mean(np.diff(dp[:, 2]) ** 2))) / 0.01 == pytest.approx(0.1 / 0.25, rel=0.15)


def test_bias_drifts_as_a_random_walk_of_its_intensity():
    params = dataclasses.replace(QUIET, position_drift_m_sqrt_s=(0.05, 0.05, 0.01))
    dp, _ = errors_over(params, 600.0)
    steps = dp[500::500] - dp[:-500:500]  # increments over 5 s: std = drift * sqrt(5 s) (* 0.97: smoothed)
    assert steps.std(axis=0) / math.sqrt(5.0) == pytest.approx([0.05, 0.05, 0.01], rel=0.2)
    assert np.abs(dp[-1]).max() > 0.05  # it wandered, it is not a noise around zero


def test_position_and_attitude_are_reported_as_they_were_latency_ago():
    params = dataclasses.replace(QUIET, latency_s=0.05, attitude_latency_s=0.02)
    dut = TelemetryErrors(params, np.random.default_rng(0))
    for k in range(1001):  # 1 kHz: moving +x at 1 m/s, yawing at 0.5 rad/s
        t = k * 1e-3
        dut.observe(t, still(t, p=(t, 0.0, 1.0), v=(1.0, 0.0, 0.0), yaw=0.5 * t))
    e = dut.estimate(1.0)
    assert e.p_world[0] == pytest.approx(0.95, abs=1e-9)
    assert so3.quat_to_euler_zyx(e.quat_wxyz)[2] == pytest.approx(0.5 * 0.98, abs=1e-9)
    ideal = TelemetryErrors(None, np.random.default_rng(0))
    ideal.observe(1.0, still(1.0, p=(1.0, 0.0, 1.0)))
    assert ideal.estimate(1.0).p_world[0] == 1.0


def test_the_emulators_position_stream_carries_the_estimate_with_the_vision_noise():
    rig = EmulatorRig(Px4EmulatorParams(estimator=VISION, seed=5))
    try:
        rig.body.p[:] = (1.0, 2.0, 0.0)
        rig.run(30.0)
        pos = rig.of_type("LOCAL_POSITION_NED", since_s=1.0)
        err = np.array([frames.ned_to_enu(np.array([m.x, m.y, m.z])) - [1.0, 2.0, 0.0] for m in pos])
        assert len(pos) > 800
        # noise 1 cm plus a 1 mm/sqrt(s) drift: a few cm, never the truth
        assert 0.005 < float(np.sqrt(np.mean(err ** 2))) < 0.05
        assert np.all(np.abs(err).max(axis=0) > 0.0)
    finally:
        rig.close()


def test_gps_errors_are_an_order_above_vision_and_runs_repeat_with_the_seed():
    for p in ("position_noise_m", "velocity_noise_m_s", "position_drift_m_sqrt_s"):
        assert min(getattr(GPS, p)) >= 3 * max(getattr(VISION, p))
    a, _ = errors_over(GPS, 5.0, seed=11)
    b, _ = errors_over(GPS, 5.0, seed=11)
    c, _ = errors_over(GPS, 5.0, seed=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert S.px4_emulator_params(S.scenario("indoor")).estimator == VISION  # the paper's lidar odometry
    for name, errors in (("gps", GPS), ("vision", VISION), ("ideal", None)):
        indoor = S.apply_overrides(S.scenario("indoor"), {"px4.estimator": name})
        assert S.px4_emulator_params(indoor).estimator == errors


# ------------------------------------------------------------------ IMU and thrust
def _imu_flu(m) -> np.ndarray:
    return frames.frd_to_flu(np.array([m.xacc, m.yacc, m.zacc]))


def test_highres_imu_reports_the_true_specific_force_at_rest_and_climbing():
    rig = EmulatorRig()
    try:
        rig.run(0.5)
        rest = rig.of_type("HIGHRES_IMU")[-1]
        assert _imu_flu(rest) == pytest.approx([0.0, 0.0, G], abs=1e-5)  # float32 on the wire
        rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        rig.run(0.2, each_ms=lambda r: r.setpoint(0.5))
        rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0)
        rig.run(1.0, each_ms=lambda r: r.setpoint(0.7))
        climb = [_imu_flu(m) for m in rig.of_type("HIGHRES_IMU", since_s=1.2)]
        thrust_accel = rig.emu.logic.throttle_to_thrust_n(0.7) / M
        assert rig.body.p[2] > 0.3
        assert np.array(climb)[:, 2] == pytest.approx(thrust_accel, rel=1e-6)  # > g: climbing
        assert thrust_accel > 1.3 * G
    finally:
        rig.close()


def test_motor_thrust_is_short_of_px4_links_curve_by_thrust_error_and_sags_with_the_battery():
    from cabletow.sim.px4_emulator import Px4Logic
    dut = Px4Logic(Px4EmulatorParams(thrust_error=0.08, battery_sag_per_min=0.03))
    link = Px4LinkLogic()
    for u in (0.3, 0.5, 0.7):
        assumed_n = M * link.accel_for_throttle(u)
        assert dut.motor_thrust_n(u, 0.0) == pytest.approx(0.92 * assumed_n, rel=1e-9)
        assert dut.motor_thrust_n(u, 60.0) == pytest.approx(0.92 * 0.97 * assumed_n, rel=1e-9)
    h0, h60 = dut.true_hover_throttle(0.0), dut.true_hover_throttle(60.0)
    assert dut.motor_thrust_n(h0, 0.0) == pytest.approx(M * G, rel=1e-9)
    assert 0.5 < h0 < h60  # above px4_link's 0.5, and rising as the battery sags
    exact = Px4Logic()
    assert exact.motor_thrust_n(0.5, 600.0) == pytest.approx(M * G, rel=1e-9)


# ------------------------------------------------------------------ calibration
IMPERFECT = Px4EmulatorParams(estimator=VISION, thrust_error=0.08, battery_sag_per_min=0.02, seed=1)


def true_hover(rig) -> float:
    return rig.emu.logic.true_hover_throttle(rig.t)


def observer_tau(rig) -> np.ndarray:
    """What the quadrotor observer estimates: the external force per kg plus the thrust the link
    did not expect (thrust delivered minus the a^q it converted), along body z."""
    r = so3.quat_to_rot(rig.body.q)
    unexpected = rig.thrust_n / M - rig.link.accel_for_throttle(rig.link.status()["last_throttle"])
    return rig.body.external_force_world / M + unexpected * r[:, 2]


def test_calibration_converges_to_the_true_hover_throttle_of_an_imperfect_vehicle():
    rig = LinkRig(emu_params=IMPERFECT)
    try:
        fly(rig, duration=8.0, z_tol=1.0)
        assert rig.link.hover_throttle == 0.5 and true_hover(rig) > 0.53  # 7 % off at the start
        rig.link.request("calibrate_start")
        rig.run(10.0, altitude_hold(1.5), disturbance=observer_tau)
        assert rig.link.hover_throttle == pytest.approx(true_hover(rig), rel=0.03)
        assert rig.link.hover_throttle == pytest.approx(true_hover(rig), rel=0.005)
        assert rig.status["calibration_paused"] == 0 and rig.link.calibration_used_s > 9.0
    finally:
        rig.close()


def _pulled_calibration(guarded: bool) -> tuple[float, float, int]:
    """Calibrate for 6 s with a 5 N cable pull 30 deg off vertical; (estimate, true, paused)."""
    rig = LinkRig(emu_params=IMPERFECT)
    try:
        fly(rig, duration=8.0, z_tol=1.0)
        rig.body.external_force_world[:] = 5.0 * np.array([math.sin(math.radians(30)), 0.0,
                                                          -math.cos(math.radians(30))])
        rig.run(1.0, altitude_hold(1.5))
        rig.link.request("calibrate_start")
        rig.run(6.0, altitude_hold(1.5), disturbance=observer_tau if guarded else None)
        return rig.link.hover_throttle, true_hover(rig), rig.status["calibration_paused"]
    finally:
        rig.close()


def test_calibration_pauses_while_a_cable_pulls():
    est, true, paused = _pulled_calibration(guarded=True)
    assert est == 0.5 and paused > 100  # never updated: the observer showed the pull throughout
    est_blind, true_blind, paused_blind = _pulled_calibration(guarded=False)
    assert paused_blind == 0 and est_blind > 1.05 * true_blind  # unguarded: the pull biases it


def test_calibration_gate_ignores_a_thrust_error_but_not_an_angled_pull():
    link = Px4LinkLogic()
    link._tel.quat_enu_flu = np.array([1.0, 0.0, 0.0, 0.0])
    link._last_sent_throttle = 0.55
    a = link.accel_for_throttle(0.55)
    link._disturbance = np.array([0.0, 0.0, -0.9])  # a 9 % thrust shortfall, as the observer sees it
    assert not link._pulled(a - 0.9)
    link._disturbance = np.array([0.6, 0.0, -0.9])  # plus a sideways pull
    assert link._pulled(a - 0.9)
    link._disturbance = np.array([0.0, 0.0, -3.5])  # more than a 30 % thrust error: a pull
    assert link._pulled(a - 3.5)


def test_a_settled_calibration_pauses_for_a_pull_along_the_thrust_axis():
    link = Px4LinkLogic()
    link._tel.quat_enu_flu = np.array([1.0, 0.0, 0.0, 0.0])
    link._last_sent_throttle = 0.55
    a = link.accel_for_throttle(0.55)
    link._disturbance = np.array([0.0, 0.0, -2.0])  # a cable hanging straight down, or a 20 % error
    assert not link._pulled(a - 2.0)  # still settling: taken for a thrust error
    link.calibration_used_s = 3.0 * link.params.calibration_time_constant_s
    assert link._pulled(a - 2.0)      # settled: a thrust error that large is gone, so a pull
    link._disturbance = np.array([0.0, 0.0, -0.3])
    assert not link._pulled(a - 0.3)  # what is left of a thrust error, battery sag: still learned


def _settled_then_pulled_down(link_params: Px4LinkParams | None) -> tuple[float, float, int]:
    """Calibrate 4 s in free flight, then 4 s with a 4 N (2.2 m/s^2) pull straight down;
    (estimate when settled, estimate at the end, paused)."""
    rig = LinkRig(emu_params=IMPERFECT, link_params=link_params)
    try:
        fly(rig, duration=8.0, z_tol=1.0)
        rig.link.request("calibrate_start")
        rig.run(4.0, altitude_hold(1.5), disturbance=observer_tau)
        settled = rig.link.hover_throttle
        assert settled == pytest.approx(true_hover(rig), rel=0.03)
        rig.body.external_force_world[:] = [0.0, 0.0, -4.0]
        rig.run(4.0, altitude_hold(1.5), disturbance=observer_tau)
        return settled, rig.link.hover_throttle, rig.status["calibration_paused"]
    finally:
        rig.close()


def test_a_vertical_pull_after_settling_leaves_the_estimate_alone():
    settled, end, paused = _settled_then_pulled_down(None)
    assert end == pytest.approx(settled, rel=0.01) and paused > 100
    # with the settling gate as wide as the first one, the pull is learned as a thrust error
    settled, end, paused = _settled_then_pulled_down(Px4LinkParams(calibration_settled_max_disturbance_m_s2=3.0))
    assert end > 1.05 * settled and paused == 0


def test_the_summary_compares_the_calibrated_hover_throttle_with_the_true_one():
    from cabletow.summary.load import LogData
    from cabletow.summary.px4 import px4_figures
    d = LogData(path="", metadata={}, run={}, duration_s=40.0, scenario_name="indoor",
                scenario={"px4": {"estimator": "vision", "thrust_error": 0.08, "battery_sag_per_min": 0.02}})
    d.px4_link = [(1.0, {"hover_throttle": 0.5, "calibrating": 1.0}),
                  (6.0, {"hover_throttle": 0.53, "calibrating": 1.0, "calibrated_s": 4.9}),
                  (7.0, {"hover_throttle": 0.534, "calibrating": 0.0, "calibrated_s": 5.0, "calibration_paused": 3.0}),
                  (20.0, {"hover_throttle": 0.534, "calibrating": 0.0})]
    s = px4_figures(d)
    from cabletow.sim.px4_emulator import Px4Logic
    expected = Px4Logic(Px4EmulatorParams(thrust_error=0.08, battery_sag_per_min=0.02)).true_hover_throttle(7.0)
    assert s["px4.hover_throttle_at_s"] == 7.0 and s["px4.hover_throttle_estimated"] == 0.534
    assert s["px4.hover_throttle_true"] == pytest.approx(expected, rel=1e-12)
    assert s["px4.hover_throttle_error"] == pytest.approx(0.534 / expected - 1.0)
    assert s["px4.calibration_paused"] == 3.0 and s["px4.estimator"] == "vision"
    old = px4_figures(LogData(path="", metadata={}, run={}, scenario=None, scenario_name=None, duration_s=None))
    assert old["px4.estimator"] == "ideal" and old["px4.hover_throttle_estimated"] is None
