"""The sim plant: MuJoCo physics of the world, the robots' low-level interfaces, sensors,
disturbances and ground truth. Pure: no LCM, no MAVLink, no clock (time is the physics time).

Interfaces
----------
* Quadruped (Unitree style): :meth:`Plant.apply_low_command` stores the latest per-motor
  command; every physics step the motor driver computes
  ``tau = tau_ff + kp (q_des - q) + kd (dq_des - dq)``, derates torque near the velocity limit
  and clamps it to ±33.5 N·m. With no command for more than ``command_timeout_s`` the motors go
  to damping mode ``tau = -kd_damp · dq`` (Unitree's protection). :meth:`Plant.low_state`
  returns the MCU's view (noisy, biased IMU; joint encoders; foot contact forces).
* Quadrotor: :meth:`Plant.apply_quadrotor_wrench` (collective thrust + body torque) goes through
  the rotor mixer :func:`cabletow.sim.world.mix` (rotor saturation); the PX4 emulator sits on
  top of this. :meth:`Plant.quadrotor_truth` is the true state.
* Sensors: :meth:`Plant.lidar_pose` (what lidar-inertial odometry would give, noisy),
  :meth:`Plant.point_cloud` (a ring of rays from the robot's lidar site).
* Ground truth: :meth:`Plant.ground_truth`.

Timing: positions and velocities are those of the current state at :attr:`Plant.time`;
forces (cable tensions, contact forces, accelerometer) are those that acted during the last
physics step (as a real sensor's sample).

The parts live beside this file: motors and cables in :mod:`.actuators`, sensors in
:mod:`.sensors`, disturbances in :mod:`.disturbances`, ground truth in :mod:`.truth`, their
parameters in :mod:`.params`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from cabletow.math.so3 import quat_to_rot as so3_rot
from cabletow.sim import world as W
from cabletow.sim.plant import actuators as A
from cabletow.sim.plant import sensors as S
from cabletow.sim.plant import truth as T
from cabletow.sim.plant.disturbances import Disturbances
from cabletow.sim.plant.params import LidarParams, PlantParams, Push
from cabletow.types import LowCommand, LowState, QuadrotorState


class Plant:
    """The MuJoCo world stepping at ``params.world.timestep_s``.

    Parameters: ``params`` (:class:`PlantParams`, or a bare :class:`WorldParams`), ``seed``
    (all noise, IMU biases and gusts derive from it: same seed + same calls -> identical
    results bit for bit).
    """

    def __init__(self, params: PlantParams | W.WorldParams | None = None, seed: int = 0):
        if params is None:
            params = PlantParams()
        elif isinstance(params, W.WorldParams):
            params = PlantParams(world=params)
        self.params = params
        self.model, self.idx = W.build_model(params.world)
        self.data = mujoco.MjData(self.model)
        self._kin = mujoco.MjData(self.model)  # scratch: kinematics of the current state
        self.data.qpos[:] = W.initial_qpos(self.model, self.idx)
        mujoco.mj_forward(self.model, self.data)
        ss = np.random.SeedSequence(seed)
        rng_imu, self._rng_lidar, rng_wind = (np.random.default_rng(s) for s in ss.spawn(3))
        self._mcu = S.McuSensors(params.imu, rng_imu)
        self._disturbances = Disturbances(params.disturbances, params.world.payload, rng_wind)
        self._cmd: LowCommand | None = None
        self._cmd_time_s = -math.inf
        self._motor_mode = "hold" if params.low_level.hold_stand_until_first_command else "damping"
        self.fell = False
        """The A1 has fallen (latched)."""
        self.crashed = False
        """The quadrotor has crashed (latched)."""
        self._kin_time = -1.0
        self._quadrotor_accel = np.zeros(3)
        """The quadrotor's acceleration over the last physics step, world [m/s^2]."""
        self._m_payload0 = float(self.model.body_mass[self.idx.payload_body])
        self._cable_window = T.CableForceWindow(
            params.truth.cable_force_window_for(params.world.cable.model), self.timestep_s)
        self._cable_damping = A.taut_damping(params.world.cable, self.idx)
        self.set_rotor_thrusts(np.zeros(4))

    # ----------------------------------------------------------------------- time, stepping
    @property
    def time(self) -> float:
        """Physics time [s]."""
        return float(self.data.time)

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def motor_mode(self) -> str:
        """"hold", "normal" or "damping" (see :class:`LowLevelParams`)."""
        return self._motor_mode

    def step(self, n_substeps: int = 1) -> None:
        """Advance physics by ``n_substeps`` timesteps; motor torques, disturbances and mode
        changes are re-evaluated every substep."""
        m, d, idx = self.model, self.data, self.idx
        for _ in range(int(n_substeps)):
            t = float(d.time)
            self._update_mode(t)
            q = d.qpos[idx.joint_qpos]
            dq = d.qvel[idx.joint_dof]
            d.ctrl[idx.motor_actuators] = A.motor_torque(
                self._motor_mode, self._cmd, q, dq, self.params.low_level)
            self._disturbances.apply(m, d, idx, t)
            A.damp_taut_cables(m, d, self._cable_damping)
            v_before = d.qvel[idx.dof_quadrotor:idx.dof_quadrotor + 3].copy()
            mujoco.mj_step(m, d)
            self._quadrotor_accel = (d.qvel[idx.dof_quadrotor:idx.dof_quadrotor + 3] - v_before) / m.opt.timestep
            self._cable_window.record(m, d, idx)
            self._disturbances.advance_gust(self.timestep_s)
            self.fell, self.crashed = T.latch_failures(d, idx, self.params.failure, self.fell,
                                                       self.crashed)
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise FloatingPointError(f"physics diverged at t={d.time:.4f} s (non-finite state)")

    def _update_mode(self, t: float) -> None:
        if self._cmd is None:
            return  # "hold" or "damping" from the start
        stale = t - self._cmd_time_s > self.params.low_level.command_timeout_s
        self._motor_mode = "damping" if stale else "normal"

    # ----------------------------------------------------------------------- quadruped
    def apply_low_command(self, cmd: LowCommand, t: float | None = None) -> bool:
        """Hand the motor drivers a new command received at time ``t`` [s] (default: now).
        A command with non-finite numbers or wrong shapes is rejected (returns False) and the
        previous one stays in force (and ages into damping mode)."""
        try:
            stacked = np.array((cmd.tau_ff, cmd.q_des, cmd.dq_des, cmd.kp, cmd.kd), dtype=float)
        except ValueError:
            return False
        if stacked.shape != (5, 12) or not np.isfinite(stacked).all():
            return False
        self._cmd = cmd
        self._cmd_time_s = self.time if t is None else float(t)
        self._update_mode(self.time)
        return True

    def low_state(self) -> LowState:
        """The A1 MCU's report: IMU (noisy, biased), joint encoders, applied torques, foot
        contact normal forces [N] (Unitree order)."""
        return self._mcu.read(self.model, self.data, self.idx, self.time)

    # ----------------------------------------------------------------------- quadrotor
    def set_rotor_thrusts(self, thrusts_n: np.ndarray) -> np.ndarray:
        """Set the four rotor thrusts [N] (order :data:`world.ROTOR_SITES`), clipped to
        [0, rotor_max_thrust_n]; non-finite -> all zero. Returns what was applied."""
        f = np.asarray(thrusts_n, dtype=float).reshape(4)
        if not np.all(np.isfinite(f)):
            f = np.zeros(4)
        f = np.clip(f, 0.0, self.params.world.quadrotor.rotor_max_thrust_n)
        self.data.ctrl[self.idx.rotor_actuators] = f
        return f

    def apply_quadrotor_wrench(self, thrust_n: float, torque_body_nm: np.ndarray) -> np.ndarray:
        """Collective thrust [N] along body +z and body torque [N·m] (FLU) through the mixer
        (rotor saturation); held until the next call. Returns the rotor thrusts [N] (4,)."""
        return self.set_rotor_thrusts(W.mix(thrust_n, torque_body_nm, self.params.world.quadrotor))

    def quadrotor_truth(self) -> QuadrotorState:
        """True quadrotor state (armed/offboard are the autopilot's business: False here)."""
        b = T.body_truth(self.data, self.idx.qpos_quadrotor, self.idx.dof_quadrotor)
        return QuadrotorState(t=self.time, p_world=b.p_world, v_world=b.v_world,
                              quat_wxyz=b.quat_wxyz, omega_body=b.omega_body,
                              landed=self._quadrotor_landed())

    def quadrotor_specific_force(self) -> np.ndarray:
        """What the quadrotor's accelerometer reads, body FLU [m/s^2]: R^T (a - g), a its
        acceleration over the last physics step (velocity change / timestep: thrust, cable, wind,
        contact, everything MuJoCo applied), g = (0, 0, -9.81). At rest: (0, 0, +9.81)."""
        b = T.body_truth(self.data, self.idx.qpos_quadrotor, self.idx.dof_quadrotor)
        r = so3_rot(b.quat_wxyz)
        return r.T @ (self._quadrotor_accel - np.asarray(self.model.opt.gravity, dtype=float))

    def _quadrotor_landed(self) -> bool:
        """In contact with anything, or its box's underside within ``world.LANDED_DISTANCE_M``
        of the surface below (a vertical ray from its centre)."""
        half_height = 0.5 * self.params.world.quadrotor.body_size_m[2]
        return (T.quadrotor_in_contact(self.data, self.idx)
                or T.quadrotor_near_surface(self.model, self._current_kinematics(), self.idx,
                                            half_height))

    def set_quadrotor_pose(self, p_world: np.ndarray, quat_wxyz: np.ndarray = (1, 0, 0, 0),
                           v_world: np.ndarray = (0, 0, 0)) -> None:
        """Teleport the quadrotor (scenario setup, tests): position [m], attitude, velocity
        [m/s], world; body rates zeroed."""
        self._set_free_body(self.idx.qpos_quadrotor, self.idx.dof_quadrotor, p_world,
                            quat_wxyz, v_world)

    def set_payload_pose(self, p_world: np.ndarray, quat_wxyz: np.ndarray = (1, 0, 0, 0),
                         v_world: np.ndarray = (0, 0, 0)) -> None:
        """Teleport the payload (scenario setup, tests)."""
        self._set_free_body(self.idx.qpos_payload, self.idx.dof_payload, p_world, quat_wxyz,
                            v_world)

    def _set_free_body(self, qadr: int, dadr: int, p, quat, v) -> None:
        q = np.asarray(quat, dtype=float)
        self.data.qpos[qadr:qadr + 3] = p
        self.data.qpos[qadr + 3:qadr + 7] = q / np.linalg.norm(q)
        self.data.qvel[dadr:dadr + 3] = v
        self.data.qvel[dadr + 3:dadr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._kin_time = -1.0

    # ----------------------------------------------------------------------- sensors
    def _current_kinematics(self) -> mujoco.MjData:
        """Scratch data holding kinematics (poses, CoM, tendons) of the current state."""
        if self._kin_time != self.data.time:
            k = self._kin
            k.qpos[:] = self.data.qpos
            k.qvel[:] = self.data.qvel
            k.time = self.data.time
            mujoco.mj_kinematics(self.model, k)
            mujoco.mj_comPos(self.model, k)
            mujoco.mj_tendon(self.model, k)
            self._kin_time = self.data.time
        return self._kin

    def lidar_pose(self, robot: str, rng: np.random.Generator | None = None,
                   params: LidarParams | None = None) -> S.PoseMeasurement:
        """Noisy pose + velocity of ``robot`` ("quadruped": trunk; "quadrotor": body) as
        lidar-inertial odometry would report it. ``rng``/``params`` default to the plant's
        lidar RNG and parameters. Rate and latency are the caller's business."""
        rng = self._rng_lidar if rng is None else rng
        p = self.params.lidar if params is None else params
        if robot == "quadruped":
            b = T.body_truth(self.data, self.idx.qpos_root, self.idx.dof_root)
        elif robot == "quadrotor":
            b = T.body_truth(self.data, self.idx.qpos_quadrotor, self.idx.dof_quadrotor)
        else:
            raise ValueError(f"robot must be 'quadruped' or 'quadrotor', not {robot!r}")
        return S.lidar_pose(b, self.time, rng, p)

    def point_cloud(self, robot: str, rng: np.random.Generator | None = None,
                    params: LidarParams | None = None) -> S.PointCloud:
        """Ring(s) of rays from ``robot``'s lidar site (sensor frame = body frame), casting
        against the geom groups the robot sees (never its own bodies); hits within
        ``max_range_m`` in the world frame, with range noise."""
        rng = self._rng_lidar if rng is None else rng
        p = self.params.lidar if params is None else params
        elev, groups = S.lidar_rings(p, robot)
        k = self._current_kinematics()
        return S.point_cloud(self.model, k, self.idx.lidar_sites[robot], elev, groups, self.time,
                             rng, p)

    # ----------------------------------------------------------------------- disturbances
    def add_push(self, push: Push) -> None:
        """Schedule another push on the A1 trunk (e.g. a fault injected at run time)."""
        self._disturbances.add_push(push)

    def push_force(self, t: float) -> np.ndarray:
        """Total push force on the trunk at time ``t`` [s], world [N] (3,)."""
        return self._disturbances.push_force(t)

    def wind_velocity(self) -> np.ndarray:
        """Current wind velocity (mean + gust), world [m/s] (3,)."""
        return self._disturbances.wind_velocity()

    # ----------------------------------------------------------------------- ground truth
    def ground_truth(self) -> T.GroundTruth:
        """Everything the metrics and the observers' checks need, at :attr:`time`."""
        m, idx, dist = self.model, self.idx, self._disturbances
        k = self._current_kinematics()
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacSubtreeCom(m, k, jac, idx.root_body)
        f_feet = T.foot_forces_world(m, self.data, idx.foot_geoms)
        return T.GroundTruth(
            t=self.time,
            quadruped_trunk=T.body_truth(self.data, idx.qpos_root, idx.dof_root),
            quadruped_com_world_m=k.subtree_com[idx.root_body].copy(),
            quadruped_com_vel_world_m_s=jac @ self.data.qvel,
            quadrotor=T.body_truth(self.data, idx.qpos_quadrotor, idx.dof_quadrotor),
            payload=T.body_truth(self.data, idx.qpos_payload, idx.dof_payload),
            cable_quadruped=T.cable_truth(m, self.data, idx, W.CABLE_QUADRUPED, k,
                                          self._cable_window.mean(W.CABLE_QUADRUPED)),
            cable_quadrotor=T.cable_truth(m, self.data, idx, W.CABLE_QUADROTOR, k,
                                          self._cable_window.mean(W.CABLE_QUADROTOR)),
            foot_contact=f_feet[:, 2] > 0.0,
            foot_force_world_n=f_feet,
            quadrotor_landed=self._quadrotor_landed(),
            motor_mode=self._motor_mode,
            added_mass_present=dist.added_mass_present,
            payload_mass_kg=float(m.body_mass[idx.payload_body]),
            push_force_world_n=dist.push_now_n.copy(),
            wind_velocity_world_m_s=dist.wind_now_m_s.copy(),
            wind_force_world_n=dist.wind_force_now_n.copy(),
            quadruped_fell=self.fell,
            quadrotor_crashed=self.crashed,
        )
