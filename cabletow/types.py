"""Typed values that algorithms exchange: the library-side twins of the LCM messages.

Algorithms import these, never the generated LCM types; ``cabletow/codec.py`` converts between
the two (one place). Arrays are numpy float64. Frames: world ENU, body FLU, quaternions
(w, x, y, z) rotating body vectors into the world frame. Leg/joint order: Unitree
(FR, FL, RR, RL; hip, thigh, calf) — see ``cabletow/models/a1.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _arr(*shape: int) -> np.ndarray:
    return np.zeros(shape)


# --------------------------------------------------------------------------- quadruped
@dataclass(frozen=True)
class LowState:
    """Unitree-style low-level state of the A1 (what the robot's MCU reports)."""

    t: float
    """Time the sample was taken [s]."""
    imu_quat_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    """IMU orientation, body(FLU)->world(ENU) [-] (4,)."""
    imu_gyro: np.ndarray = field(default_factory=lambda: _arr(3))
    """Angular velocity, body frame [rad/s] (3,)."""
    imu_accel: np.ndarray = field(default_factory=lambda: _arr(3))
    """Specific force, body frame [m/s^2] (3,) (reads +9.81 on z at rest)."""
    q: np.ndarray = field(default_factory=lambda: _arr(12))
    """Joint positions [rad] (12,), Unitree order."""
    dq: np.ndarray = field(default_factory=lambda: _arr(12))
    """Joint velocities [rad/s] (12,)."""
    tau_est: np.ndarray = field(default_factory=lambda: _arr(12))
    """Estimated joint torques [N·m] (12,)."""
    foot_force: np.ndarray = field(default_factory=lambda: _arr(4))
    """Foot contact sensor reading, normal force [N] (4,), Unitree leg order."""


@dataclass(frozen=True)
class LowCommand:
    """Unitree-style per-motor command: tau = tau_ff + kp (q_des - q) + kd (dq_des - dq)."""

    t: float
    tau_ff: np.ndarray = field(default_factory=lambda: _arr(12))
    """Feed-forward torque [N·m] (12,)."""
    q_des: np.ndarray = field(default_factory=lambda: _arr(12))
    """Joint position target [rad] (12,)."""
    dq_des: np.ndarray = field(default_factory=lambda: _arr(12))
    """Joint velocity target [rad/s] (12,)."""
    kp: np.ndarray = field(default_factory=lambda: _arr(12))
    """Position gain [N·m/rad] (12,)."""
    kd: np.ndarray = field(default_factory=lambda: _arr(12))
    """Velocity gain [N·m·s/rad] (12,)."""


@dataclass(frozen=True)
class BaseState:
    """Estimated floating-base state of the A1 (the estimator's output)."""

    t: float
    quat_wxyz: np.ndarray
    """Trunk orientation, body->world [-] (4,)."""
    p_world: np.ndarray
    """Trunk (base link origin) position, world [m] (3,)."""
    v_world: np.ndarray
    """Trunk linear velocity, world [m/s] (3,)."""
    omega_body: np.ndarray
    """Trunk angular velocity, body [rad/s] (3,)."""
    q: np.ndarray
    """Joint positions [rad] (12,), Unitree order."""
    dq: np.ndarray
    """Joint velocities [rad/s] (12,)."""
    contact: np.ndarray
    """Estimated foot contact (4,) bool, Unitree order."""
    foot_force_world: np.ndarray = field(default_factory=lambda: np.zeros((4, 3)))
    """Estimated ground reaction force on each foot, world [N] (4, 3), Unitree order (from
    the joint torques: :mod:`cabletow.quadruped.contact_forces`)."""

    def extrapolated(self, t: float) -> "BaseState":
        """This state carried to time ``t`` [s] at its present velocities: what an estimator
        publishes for a tick whose sensor sample was lost (a few ms; contacts held)."""
        from cabletow.math.so3 import Exp, quat_to_rot, rot_to_quat

        dt = float(t) - self.t
        rot = quat_to_rot(np.asarray(self.quat_wxyz, dtype=float)) @ Exp(np.asarray(self.omega_body) * dt)
        return BaseState(float(t), rot_to_quat(rot), self.p_world + self.v_world * dt, self.v_world.copy(),
                         self.omega_body.copy(), self.q + self.dq * dt, self.dq.copy(), self.contact.copy(),
                         self.foot_force_world.copy())


@dataclass(frozen=True)
class QuadrupedPlan:
    """A solution of the quadruped MPC (9), sampled at the horizon's knots.

    State x = col{theta, p, omega, v, q} (paper III-B1): theta = (roll, pitch, yaw) Z-Y-X Euler
    angles [rad] (R = Rz(yaw) Ry(pitch) Rx(roll), body->world); p = CoM position, world [m];
    omega = base angular velocity, body [rad/s]; v = CoM linear velocity, body [m/s];
    q = joint positions [rad], Unitree order. Input u = col{f_1..f_4, v^j}: ground reaction
    forces of the feet, body frame [N], Unitree leg order, and joint velocities [rad/s].
    """

    t0: float
    """Time of knot 0 [s]."""
    dt: float
    """Knot spacing [s]."""
    x: np.ndarray
    """(N+1, 24) predicted states."""
    u: np.ndarray
    """(N, 24) planned inputs."""
    contact: np.ndarray
    """(N, 4) bool, planned contact set C per knot."""
    foot_pos_world: np.ndarray
    """(N+1, 4, 3) desired foot positions, world [m] (stance: foothold; swing: swing curve)."""
    foot_vel_world: np.ndarray
    """(N+1, 4, 3) desired foot velocities, world [m/s]."""

    @property
    def horizon(self) -> int:
        return int(self.u.shape[0])


# --------------------------------------------------------------------------- quadrotor
@dataclass(frozen=True)
class QuadrotorState:
    """Quadrotor state x^q = col{p^q, v^q, R^q} (paper III-B2), world ENU / body FLU."""

    t: float
    p_world: np.ndarray
    """Position [m] (3,)."""
    v_world: np.ndarray
    """Velocity [m/s] (3,)."""
    quat_wxyz: np.ndarray
    """Attitude, body(FLU)->world(ENU) [-] (4,)."""
    omega_body: np.ndarray = field(default_factory=lambda: _arr(3))
    """Body angular rate, FLU [rad/s] (3,)."""
    armed: bool = False
    offboard: bool = False
    landed: bool = True
    command_t: float | None = None
    """Stamp [s] of the MPC command (:attr:`QuadrotorCommand.t`) whose setpoint the autopilot held
    over (previous sample, t], as px4_link forwarded it; None: a hover or idle setpoint, or not known."""


@dataclass(frozen=True)
class QuadrotorCommand:
    """Control input u^q = col{a^q, omega^q} (paper III-B2)."""

    t: float
    thrust_accel: float
    """Collective thrust acceleration a^q along body +z [m/s^2] (hover ≈ 9.81)."""
    body_rates: np.ndarray
    """Body angular rate setpoint omega^q, FLU [rad/s] (3,)."""


# --------------------------------------------------------------------------- shared
@dataclass(frozen=True)
class PredictedTrajectory:
    """A robot's predicted trajectory, sent to the other robot's MPC ((9c), (10a), (10c))."""

    t0: float
    """Time of sample 0 [s]."""
    dt: float
    """Sample spacing [s]."""
    p_world: np.ndarray
    """(N+1, 3) positions (quadruped: CoM; quadrotor: body centre), world [m]."""
    v_world: np.ndarray
    """(N+1, 3) velocities, world [m/s]."""

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time ``t`` [s]: linear interpolation inside the horizon,
        constant-velocity extrapolation past its end, first sample before its start."""
        n = self.p_world.shape[0]
        s = (t - self.t0) / self.dt
        if s <= 0.0:
            return self.p_world[0].copy(), self.v_world[0].copy()
        if s >= n - 1:
            extra = (s - (n - 1)) * self.dt
            return self.p_world[-1] + extra * self.v_world[-1], self.v_world[-1].copy()
        i = int(np.floor(s))
        a = s - i
        p = (1 - a) * self.p_world[i] + a * self.p_world[i + 1]
        v = (1 - a) * self.v_world[i] + a * self.v_world[i + 1]
        return p, v


@dataclass(frozen=True)
class Obstacle:
    """A local obstacle p_o ((9d), (10d)) as a vertical cylinder/sphere footprint."""

    center_world: np.ndarray
    """Centre, world [m] (3,)."""
    radius_m: float
    """Radius of the bounding circle in the x-y plane [m]."""


# --------------------------------------------------------------------------- mission
@dataclass(frozen=True)
class MissionGoal:
    """The operator's goal and reference (mission_goal_t), as the quadrotor stack reads it."""

    t: float
    """Time the goal was issued [s]."""
    payload_goal_world: np.ndarray
    """Payload goal position, world [m] (3,)."""
    speed_m_s: float
    """Commanded transport speed [m/s]."""
    formation_offset_world: np.ndarray
    """p^d of (10a): desired quadruped CoM minus quadrotor position, world [m] (3,)."""
    quadrotor_height_m: float
    """Flight height of the quadrotor before it forms up (take-off and hover target) [m]."""
    phase: int
    """0 = wait, 1 = go (form up and tow), 2 = stop and land [-]."""
