"""The one conversion layer between LCM messages (``cabletow.msgs``) and library values
(``cabletow.types``). Nodes call these; algorithms never see LCM types.

Each ``*_to_msg`` fills ``utime`` from the value's time; the runner sets ``seq``.
"""

from __future__ import annotations

import numpy as np

from cabletow import msgs
from cabletow import types as T
from cabletow.runtime.node import from_utime, to_utime


def _a(x, n=None) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    return arr if n is None else arr.reshape(n)


def _l(x) -> list[float]:
    return [float(v) for v in np.asarray(x, dtype=float).ravel()]


# --------------------------------------------------------------------------- low level
def low_state_to_msg(v: T.LowState, motor_mode: int = 0) -> msgs.low_state_t:
    m = msgs.low_state_t()
    m.utime = to_utime(v.t)
    m.imu_quat, m.imu_gyro, m.imu_accel = _l(v.imu_quat_wxyz), _l(v.imu_gyro), _l(v.imu_accel)
    m.q, m.dq, m.tau_est, m.foot_force = _l(v.q), _l(v.dq), _l(v.tau_est), _l(v.foot_force)
    m.motor_mode = motor_mode
    return m


def low_state_from_msg(m: msgs.low_state_t) -> T.LowState:
    return T.LowState(from_utime(m.utime), _a(m.imu_quat), _a(m.imu_gyro), _a(m.imu_accel),
                      _a(m.q), _a(m.dq), _a(m.tau_est), _a(m.foot_force))


def low_cmd_to_msg(v: T.LowCommand) -> msgs.low_cmd_t:
    m = msgs.low_cmd_t()
    m.utime = to_utime(v.t)
    m.tau_ff, m.q_des, m.dq_des, m.kp, m.kd = map(_l, (v.tau_ff, v.q_des, v.dq_des, v.kp, v.kd))
    return m


def low_cmd_from_msg(m: msgs.low_cmd_t) -> T.LowCommand:
    return T.LowCommand(from_utime(m.utime), _a(m.tau_ff), _a(m.q_des), _a(m.dq_des), _a(m.kp), _a(m.kd))


# --------------------------------------------------------------------------- quadruped
def base_state_to_msg(v: T.BaseState, rpy: np.ndarray) -> msgs.base_state_t:
    m = msgs.base_state_t()
    m.utime = to_utime(v.t)
    m.quat, m.rpy, m.p, m.v, m.omega = map(_l, (v.quat_wxyz, rpy, v.p_world, v.v_world, v.omega_body))
    m.q, m.dq = _l(v.q), _l(v.dq)
    m.contact = [bool(c) for c in v.contact]
    m.foot_force = _l(np.asarray(v.foot_force_world).reshape(12))
    return m


def base_state_from_msg(m: msgs.base_state_t) -> T.BaseState:
    return T.BaseState(from_utime(m.utime), _a(m.quat), _a(m.p), _a(m.v), _a(m.omega),
                       _a(m.q), _a(m.dq), np.array(m.contact, dtype=bool),
                       _a(m.foot_force).reshape(4, 3))


def plan_to_msg(v: T.QuadrupedPlan, source: int = 0) -> msgs.quadruped_plan_t:
    m = msgs.quadruped_plan_t()
    n = v.horizon
    m.utime = to_utime(v.t0)
    m.t0_utime, m.dt, m.n = to_utime(v.t0), float(v.dt), n
    m.x = [_l(r) for r in v.x[:n]]
    m.x_final = _l(v.x[n])
    m.u = [_l(r) for r in v.u]
    m.contact = [[bool(c) for c in r] for r in v.contact]
    m.foot_pos = [_l(r) for r in v.foot_pos_world[:n]]
    m.foot_vel = [_l(r) for r in v.foot_vel_world[:n]]
    m.source = source
    return m


def plan_from_msg(m: msgs.quadruped_plan_t) -> T.QuadrupedPlan:
    n = m.n
    x = np.vstack([np.asarray(m.x, dtype=float).reshape(n, 24), _a(m.x_final, (1, 24))])
    fp = np.asarray(m.foot_pos, dtype=float).reshape(n, 4, 3)
    fv = np.asarray(m.foot_vel, dtype=float).reshape(n, 4, 3)
    return T.QuadrupedPlan(from_utime(m.t0_utime), m.dt, x, np.asarray(m.u, dtype=float).reshape(n, 24),
                           np.asarray(m.contact, dtype=bool).reshape(n, 4),
                           np.concatenate([fp, fp[-1:]]), np.concatenate([fv, fv[-1:]]))


def contact_forces_to_msg(t: float, force_world: np.ndarray, contact: np.ndarray) -> msgs.contact_forces_t:
    m = msgs.contact_forces_t()
    m.utime = to_utime(t)
    m.force = _l(force_world)
    m.contact = [bool(c) for c in contact]
    return m


def contact_forces_from_msg(m: msgs.contact_forces_t) -> tuple[np.ndarray, np.ndarray]:
    return _a(m.force, (4, 3)), np.array(m.contact, dtype=bool)


# --------------------------------------------------------------------------- quadrotor
def quadrotor_state_to_msg(v: T.QuadrotorState, accel_body=(0.0, 0.0, 0.0),
                           main_mode: int = 0, sub_mode: int = 0) -> msgs.quadrotor_state_t:
    m = msgs.quadrotor_state_t()
    m.utime = to_utime(v.t)
    m.p, m.v, m.quat, m.omega, m.accel = map(_l, (v.p_world, v.v_world, v.quat_wxyz, v.omega_body, accel_body))
    m.armed, m.offboard, m.landed = bool(v.armed), bool(v.offboard), bool(v.landed)
    m.px4_main_mode, m.px4_sub_mode = int(main_mode), int(sub_mode)
    m.command_utime = to_utime(v.command_t) if v.command_t is not None else 0  # 0 = none
    return m


def quadrotor_state_from_msg(m: msgs.quadrotor_state_t) -> T.QuadrotorState:
    return T.QuadrotorState(from_utime(m.utime), _a(m.p), _a(m.v), _a(m.quat), _a(m.omega),
                            bool(m.armed), bool(m.offboard), bool(m.landed),
                            from_utime(m.command_utime) if m.command_utime else None)


def quadrotor_command_to_msg(v: T.QuadrotorCommand, request: int = 0, source: int = 0) -> msgs.quadrotor_command_t:
    m = msgs.quadrotor_command_t()
    m.utime = to_utime(v.t)
    m.thrust_accel = float(v.thrust_accel)
    m.body_rates = _l(v.body_rates)
    m.request, m.source = int(request), int(source)
    return m


def quadrotor_command_from_msg(m: msgs.quadrotor_command_t) -> T.QuadrotorCommand:
    return T.QuadrotorCommand(from_utime(m.utime), float(m.thrust_accel), _a(m.body_rates))


# --------------------------------------------------------------------------- shared
def trajectory_to_msg(v: T.PredictedTrajectory, robot: int) -> msgs.predicted_trajectory_t:
    m = msgs.predicted_trajectory_t()
    m.utime = to_utime(v.t0)
    m.robot, m.t0_utime, m.dt = int(robot), to_utime(v.t0), float(v.dt)
    m.n = int(v.p_world.shape[0])
    m.p = [_l(r) for r in v.p_world]
    m.v = [_l(r) for r in v.v_world]
    return m


def trajectory_from_msg(m: msgs.predicted_trajectory_t) -> T.PredictedTrajectory:
    return T.PredictedTrajectory(from_utime(m.t0_utime), m.dt, np.asarray(m.p, dtype=float).reshape(m.n, 3),
                                 np.asarray(m.v, dtype=float).reshape(m.n, 3))


def obstacles_to_msg(t: float, obstacles: list[T.Obstacle]) -> msgs.obstacle_list_t:
    m = msgs.obstacle_list_t()
    m.utime = to_utime(t)
    m.n = len(obstacles)
    m.center = [_l(o.center_world) for o in obstacles]
    m.radius = [float(o.radius_m) for o in obstacles]
    return m


def obstacles_from_msg(m: msgs.obstacle_list_t) -> list[T.Obstacle]:
    return [T.Obstacle(_a(c), float(r)) for c, r in zip(m.center, m.radius)]


# --------------------------------------------------------------------------- quadrotor stack extras
def quadrotor_command_meta_from_msg(m: msgs.quadrotor_command_t) -> tuple[int, int]:
    """(request, source) of a command: request 0 none / 1 arm + offboard / 2 land / 3 disarm;
    source 0 fresh solve / 1 previous solution shifted / 2 hover or ground command."""
    return int(m.request), int(m.source)


def quadrotor_observer_to_msg(v, enabled: bool):
    """``v``: :class:`cabletow.quadrotor.observer.ObserverEstimate` -> quadrotor_observer_t."""
    m = msgs.quadrotor_observer_t()
    m.utime = to_utime(v.t)
    m.tau_1, m.tau_2, m.p_hat, m.v_hat = map(_l, (v.tau_1, v.tau_2, v.p_hat, v.v_hat))
    m.enabled, m.valid = bool(enabled), bool(v.valid)
    return m


def quadrotor_observer_from_msg(m: msgs.quadrotor_observer_t):
    """quadrotor_observer_t -> :class:`cabletow.quadrotor.observer.ObserverEstimate`."""
    from cabletow.quadrotor.observer import ObserverEstimate
    return ObserverEstimate(from_utime(m.utime), _a(m.tau_1), _a(m.tau_2), _a(m.p_hat), _a(m.v_hat), bool(m.valid))


def mission_goal_to_msg(v: T.MissionGoal) -> msgs.mission_goal_t:
    m = msgs.mission_goal_t()
    m.utime = to_utime(v.t)
    m.payload_goal, m.formation_offset = _l(v.payload_goal_world), _l(v.formation_offset_world)
    m.speed, m.quadrotor_height, m.phase = float(v.speed_m_s), float(v.quadrotor_height_m), int(v.phase)
    return m


def mission_goal_from_msg(m: msgs.mission_goal_t) -> T.MissionGoal:
    return T.MissionGoal(from_utime(m.utime), _a(m.payload_goal), float(m.speed), _a(m.formation_offset),
                         float(m.quadrotor_height), int(m.phase))


# --------------------------------------------------------------------------- raw datagrams
def pack_datagrams(items: list[bytes]) -> msgs.link_datagrams_t:
    """UDP datagrams of one step as one message (the robot link's, unitree_link's)."""
    m = msgs.link_datagrams_t()
    m.n_datagrams = len(items)
    m.sizes = [len(x) for x in items]
    m.data = b"".join(items)
    m.n_bytes = len(m.data)
    return m


def split_datagrams(m: msgs.link_datagrams_t) -> list[bytes]:
    """The datagrams of :func:`pack_datagrams`' message, in order."""
    out, at = [], 0
    for size in m.sizes:
        out.append(bytes(m.data[at:at + size]))
        at += size
    return out
