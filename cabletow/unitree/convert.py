"""The one conversion between the A1's SDK datagrams (:mod:`cabletow.unitree.protocol`) and
cabletow's low-level values (:class:`~cabletow.types.LowState`, :class:`~cabletow.types.LowCommand`).

unitree_link uses one direction (LowState datagrams in, commands out), the sim plant's A1
emulator the other. Frames need no change: the SDK's IMU is in the body frame (x forward,
y left, z up) with a (w, x, y, z) quaternion, as LOW_STATE is. Joints are mapped by
:data:`SDK_MOTOR`; the foot sensors by a scale, since the SDK reports raw counts.
"""

from __future__ import annotations

import numpy as np

from cabletow import types as T
from cabletow.unitree import protocol as P

SDK_MOTOR = np.arange(P.N_MOTORS)
"""SDK motor index of each joint in Unitree order (FR, FL, RR, RL legs; hip, thigh, calf): the
SDK's ``FR_0`` .. ``RL_2`` are that same order."""


def low_state_from_sdk(s: P.LowState, t: float, newton_per_count: float) -> T.LowState:
    """A received LowState as the robot's low-level state at time ``t`` [s]."""
    return T.LowState(t, s.quaternion.copy(), s.gyroscope.copy(), s.accelerometer.copy(), s.q[SDK_MOTOR],
                      s.dq[SDK_MOTOR], s.tau_est[SDK_MOTOR], s.foot_force * newton_per_count)


def sdk_from_low_state(v: T.LowState, tick_us: int, newton_per_count: float) -> P.LowState:
    """The LowState datagram the robot sends for state ``v`` (the emulator's direction)."""
    q, dq, tau = (np.zeros(P.N_MOTORS) for _ in range(3))
    q[SDK_MOTOR], dq[SDK_MOTOR], tau[SDK_MOTOR] = v.q, v.dq, v.tau_est
    return P.LowState(np.asarray(v.imu_quat_wxyz, float), np.asarray(v.imu_gyro, float),
                      np.asarray(v.imu_accel, float), q, dq, tau,
                      np.asarray(v.foot_force, float) / newton_per_count, tick_us)


def sdk_from_low_command(c: T.LowCommand, reserve: int = 0) -> P.LowCmd:
    """The LowCmd datagram carrying command ``c`` (every motor in closed-loop mode)."""
    out = P.LowCmd(reserve=reserve)
    for name, value in (("q", c.q_des), ("dq", c.dq_des), ("tau", c.tau_ff), ("kp", c.kp), ("kd", c.kd)):
        getattr(out, name)[SDK_MOTOR] = value
    return out


def low_command_from_sdk(c: P.LowCmd, t: float) -> T.LowCommand:
    """A received LowCmd as the command applied from time ``t`` [s] (a motor not in closed-loop
    mode gets no torque)."""
    servo = (c.mode[SDK_MOTOR] == P.MOTOR_SERVO).astype(float)
    return T.LowCommand(t, c.tau[SDK_MOTOR] * servo, c.q[SDK_MOTOR], c.dq[SDK_MOTOR], c.kp[SDK_MOTOR] * servo,
                        c.kd[SDK_MOTOR] * servo)
