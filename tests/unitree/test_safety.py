"""MotorSafety: limits, damping on a stale command, the ramp from the current pose."""

from __future__ import annotations

import numpy as np
import pytest

from cabletow.models import a1
from cabletow.types import LowCommand
from cabletow.unitree.safety import DAMPING, NORMAL, RAMP, MotorSafety, MotorSafetyParams

STAND = a1.STAND_JOINT_POSITIONS_RAD


def cmd(t: float, q_des=STAND, tau=1.0, kp=20.0, kd=1.0, dq=0.0) -> LowCommand:
    return LowCommand(t, np.full(12, tau), np.array(q_des, float), np.full(12, dq), np.full(12, kp), np.full(12, kd))


def test_no_state_or_no_command_is_damping() -> None:
    s = MotorSafety()
    for out in (s.command(0.0, None, STAND), s.command(0.0, cmd(0.0), None)):
        assert np.all(out.kp == 0) and np.all(out.kd == 5.0) and np.all(out.tau_ff == 0)


def test_ramp_starts_at_the_measured_pose_and_reaches_the_command() -> None:
    s = MotorSafety(MotorSafetyParams(ramp_s=0.5))
    crouch = STAND + 0.3
    first = s.command(1.0, cmd(1.0), crouch)
    assert s.mode == RAMP
    assert np.allclose(first.q_des, crouch) and np.allclose(first.kp, 20.0) and np.allclose(first.tau_ff, 1.0)
    half = s.command(1.25, cmd(1.25, dq=2.0), crouch)
    assert np.allclose(half.q_des, crouch + 0.5 * (STAND - crouch)) and np.allclose(half.dq_des, 1.0)
    end = s.command(1.5, cmd(1.5), crouch)
    assert s.mode == NORMAL and np.allclose(end.q_des, STAND)


def test_a_stale_command_turns_into_damping_after_the_timeout_then_ramps_again() -> None:
    p = MotorSafetyParams(command_timeout_s=0.02, ramp_s=0.0)
    s = MotorSafety(p)
    last = cmd(2.0)
    assert s.command(2.0, last, STAND).kp[0] == 20.0
    assert s.command(2.02, last, STAND).kp[0] == 20.0            # at the timeout: still the command
    damped = s.command(2.022, last, STAND)                        # one WBC period later: damping
    assert s.mode == DAMPING and damped.kp[0] == 0.0 and damped.kd[0] == p.damping_kd_nm_s_rad
    assert s.counts["damping_entries"] == 1
    s2 = MotorSafety(MotorSafetyParams(command_timeout_s=0.02, ramp_s=0.4))
    s2.command(0.0, cmd(0.0), STAND)
    s2.command(0.5, cmd(0.0), STAND)                              # stale: damping
    back = s2.command(0.6, cmd(0.6, q_des=STAND + 0.2), STAND - 0.1)
    assert s2.mode == RAMP and np.allclose(back.q_des, STAND - 0.1)


@pytest.mark.parametrize("field,value,attr,expect", [
    ("tau", 80.0, "tau_ff", a1.MOTOR_TORQUE_LIMIT_NM),
    ("kp", 5000.0, "kp", 150.0),
    ("kd", 400.0, "kd", 10.0),
    ("dq", 99.0, "dq_des", a1.MOTOR_VELOCITY_LIMIT_RAD_S),
])
def test_limits_are_applied_and_counted(field, value, attr, expect) -> None:
    s = MotorSafety(MotorSafetyParams(ramp_s=0.0))
    out = s.command(0.0, cmd(0.0, **{field: value}), STAND)
    assert np.allclose(getattr(out, attr), expect)
    assert s.counts[f"clamped_{field}"] == 1


def test_position_targets_stay_in_the_urdf_range_and_nan_is_no_command() -> None:
    lower, upper = a1.joint_position_limits()
    s = MotorSafety(MotorSafetyParams(ramp_s=0.0))
    wild = np.tile([2.0, 5.0, -3.0], 4)
    out = s.command(0.0, cmd(0.0, q_des=wild), STAND)
    assert np.all(out.q_des <= upper) and np.all(out.q_des >= lower) and out.q_des[1] == pytest.approx(upper[1])
    bad = cmd(0.1)
    bad.tau_ff[3] = np.nan
    assert s.command(0.1, bad, STAND).kp[0] == 0.0 and s.mode == DAMPING


def test_after_forced_damping_the_next_command_ramps_in_within_the_joint_range() -> None:
    lower, _ = a1.joint_position_limits()
    s = MotorSafety(MotorSafetyParams(ramp_s=0.5))
    s.command(0.0, cmd(0.0), STAND)
    s.command(0.6, cmd(0.6), STAND)
    assert s.mode == NORMAL
    s.force_damping()                                             # a failed step sent damping
    assert s.mode == DAMPING and s.counts["damping_entries"] == 1
    lying = STAND.copy()
    lying[2] = lower[2] - 0.1                                     # a calf beyond its URDF stop
    back = s.command(0.7, cmd(0.7), lying)
    assert s.mode == RAMP and back.q_des[2] == pytest.approx(lower[2]) and np.allclose(back.q_des[:2], STAND[:2])
    early = s.command(0.65, cmd(0.65), lying)                     # time going back: no extrapolation
    assert np.all(early.q_des >= lower)
