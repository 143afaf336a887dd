"""A1 low-level interface: PD law, torque limits, stand hold, damping-mode protection."""

import math

import numpy as np

from cabletow.models import a1
from cabletow.sim import plant as P
from cabletow.types import LowCommand


def _tilt_deg(quat):
    w, x, y, z = quat
    return math.degrees(math.acos(np.clip(1 - 2 * (x * x + y * y), -1, 1)))


def test_a1_stands_under_pd_hold():
    dut = P.Plant(P.PlantParams(), seed=1)
    for _ in range(1000):  # 2 s at 500 Hz command rate
        dut.apply_low_command(P.stand_hold_command(dut.time, kp=60.0, kd=2.0))
        dut.step(2)
        gt = dut.ground_truth()
        assert gt.quadruped_trunk.p_world[2] > 0.2
        assert _tilt_deg(gt.quadruped_trunk.quat_wxyz) < 5.0
    assert dut.motor_mode == "normal"
    assert not gt.quadruped_fell
    assert gt.foot_contact.all()
    # feet carry the robot's weight (the cable is slack)
    assert abs(gt.foot_force_world_n[:, 2].sum() - 13.741 * 9.81) < 0.05 * 13.741 * 9.81
    ls = dut.low_state()
    np.testing.assert_allclose(ls.imu_accel, [0, 0, 9.81], atol=0.5)
    assert np.all(ls.foot_force > 10.0)


def test_unitree_pd_law_and_clamp():
    p = P.LowLevelParams()
    q = np.zeros(12)
    dq = np.full(12, 0.5)
    cmd = LowCommand(t=0.0, tau_ff=np.full(12, 1.0), q_des=np.full(12, 0.1),
                     dq_des=np.zeros(12), kp=np.full(12, 20.0), kd=np.full(12, 1.0))
    np.testing.assert_allclose(P.motor_torque("normal", cmd, q, dq, p), 1.0 + 2.0 - 0.5)
    big = LowCommand(t=0.0, tau_ff=np.full(12, 100.0))
    np.testing.assert_allclose(P.motor_torque("normal", big, q, dq, p), a1.MOTOR_TORQUE_LIMIT_NM)
    # at the speed limit no torque pushes further, braking torque still allowed
    fast = np.full(12, p.velocity_limit_rad_s)
    assert np.all(P.motor_torque("normal", big, q, fast, p) == 0.0)
    assert np.all(P.motor_torque("normal", big, q, -fast, p) == a1.MOTOR_TORQUE_LIMIT_NM)
    np.testing.assert_allclose(P.motor_torque("damping", None, q, dq, p),
                               -p.damping_kd_nm_s_rad * dq)


def test_damping_mode_after_50ms_without_commands():
    dut = P.Plant(P.PlantParams(), seed=0)
    assert dut.motor_mode == "hold"
    dut.apply_low_command(P.stand_hold_command(0.0))
    assert dut.motor_mode == "normal"
    dut.step(45)
    assert dut.motor_mode == "normal"
    dut.step(10)  # t = 55 ms > 50 ms since the last command
    assert dut.motor_mode == "damping"
    assert dut.ground_truth().motor_mode == "damping"
    dq = dut.data.qvel[dut.idx.joint_dof].copy()
    dut.step(1)
    np.testing.assert_allclose(dut.low_state().tau_est,
                               np.clip(-P.LowLevelParams().damping_kd_nm_s_rad * dq, -33.5, 33.5))
    dut.apply_low_command(P.stand_hold_command(dut.time))
    assert dut.motor_mode == "normal"


def test_bad_command_rejected():
    dut = P.Plant(P.PlantParams(), seed=0)
    bad = LowCommand(t=0.0, tau_ff=np.full(12, np.nan))
    assert not dut.apply_low_command(bad)
    assert dut.motor_mode == "hold"
    assert not dut.apply_low_command(LowCommand(t=0.0, kp=np.zeros(3)))
