"""The sensors of the sim plant, each a noisy view of the true state:

* the A1 MCU's report (:class:`McuSensors`): IMU orientation, gyro and accelerometer with white
  noise and a bias drawn once per run, joint encoders, applied torques, foot contact normal
  forces;
* lidar-inertial odometry (:func:`lidar_pose`): the body's pose and velocity with noise;
* the lidar's point cloud (:func:`point_cloud`): rings of rays from the robot's lidar site
  cast against the geom groups that robot sees.

Rates and latencies are the caller's business; every draw comes from the generator passed in,
so a seeded run is repeatable bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from cabletow.sim import world as W
from cabletow.sim.plant.params import ImuParams, LidarParams
from cabletow.sim.plant.truth import BodyTruth, foot_forces_world
from cabletow.types import LowState


@dataclass(frozen=True)
class PoseMeasurement:
    """What lidar-inertial odometry reports (noisy)."""

    t: float
    p_world: np.ndarray
    """Body (trunk / quadrotor) origin, world [m] (3,)."""
    quat_wxyz: np.ndarray
    """body->world [-] (4,)."""
    v_world: np.ndarray
    """Linear velocity, world [m/s] (3,)."""


@dataclass(frozen=True)
class PointCloud:
    t: float
    origin_world: np.ndarray
    """Sensor origin, world [m] (3,)."""
    points_world: np.ndarray
    """(N, 3) ray hits, world [m] (rays without a hit within range are dropped)."""


def _small_rotation_quat(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([1.0, 0, 0, 0])
    axis = rotvec / angle
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


class McuSensors:
    """The A1 MCU's sensors with ``params``' noise; the IMU biases are drawn from ``rng`` once,
    here, and every reading draws its noise from it."""

    def __init__(self, params: ImuParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng
        self._gyro_bias = rng.normal(0.0, params.gyro_bias_rad_s, 3)
        self._accel_bias = rng.normal(0.0, params.accel_bias_m_s2, 3)

    def read(self, m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex, t: float) -> LowState:
        """The MCU's report at time ``t`` [s]: IMU (noisy, biased), joint encoders, applied
        torques, foot contact normal forces [N] (Unitree order)."""
        ip, rng = self.params, self._rng
        qr = idx.qpos_root
        quat = _quat_mul(d.qpos[qr + 3:qr + 7].copy(),
                         _small_rotation_quat(rng.normal(0.0, ip.orientation_noise_rad, 3)))
        gyro = d.qvel[idx.dof_root + 3:idx.dof_root + 6] + self._gyro_bias + rng.normal(
            0.0, ip.gyro_noise_rad_s, 3)
        acc_adr = idx.accel_sensor_adr
        accel = d.sensordata[acc_adr:acc_adr + 3] + self._accel_bias + rng.normal(
            0.0, ip.accel_noise_m_s2, 3)
        q = d.qpos[idx.joint_qpos] + rng.normal(0.0, ip.joint_position_noise_rad, 12)
        dq = d.qvel[idx.joint_dof] + rng.normal(0.0, ip.joint_velocity_noise_rad_s, 12)
        f_world = foot_forces_world(m, d, idx.foot_geoms)
        fn = np.maximum(f_world[:, 2] + rng.normal(0.0, ip.foot_force_noise_n, 4), 0.0)
        return LowState(
            t=t, imu_quat_wxyz=quat / np.linalg.norm(quat), imu_gyro=gyro,
            imu_accel=accel, q=q, dq=dq, tau_est=d.actuator_force[idx.motor_actuators].copy(),
            foot_force=fn,
        )


def lidar_pose(b: BodyTruth, t: float, rng: np.random.Generator, p: LidarParams
               ) -> PoseMeasurement:
    """The true pose + velocity ``b`` at time ``t`` [s] as lidar-inertial odometry would
    report it, with ``p``'s noise."""
    quat = _quat_mul(b.quat_wxyz, _small_rotation_quat(
        rng.normal(0.0, p.orientation_noise_rad, 3)))
    return PoseMeasurement(
        t=t,
        p_world=b.p_world + rng.normal(0.0, p.position_noise_m, 3),
        quat_wxyz=quat / np.linalg.norm(quat),
        v_world=b.v_world + rng.normal(0.0, p.velocity_noise_m_s, 3),
    )


def lidar_rings(p: LidarParams, robot: str) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """(elevations of the rings [rad], geom groups seen) of ``robot``'s lidar."""
    if robot == "quadruped":
        return p.quadruped_elevations_rad, p.quadruped_visible_groups
    if robot == "quadrotor":
        return p.quadrotor_elevations_rad, p.quadrotor_visible_groups
    raise ValueError(f"robot must be 'quadruped' or 'quadrotor', not {robot!r}")


def point_cloud(m: mujoco.MjModel, k: mujoco.MjData, site: int, elev: tuple[float, ...],
                groups: tuple[int, ...], t: float, rng: np.random.Generator, p: LidarParams
                ) -> PointCloud:
    """Rings of rays at elevations ``elev`` [rad] from the lidar site ``site`` (sensor frame =
    body frame) in the kinematics ``k`` at time ``t`` [s], casting against the geom groups
    ``groups`` (:func:`lidar_rings`: never the robot's own bodies); hits within
    ``max_range_m`` in the world frame, with range noise."""
    origin = k.site_xpos[site].copy()
    R = k.site_xmat[site].reshape(3, 3)
    az = np.linspace(0.0, 2 * math.pi, p.n_azimuth, endpoint=False)
    el = np.asarray(elev, dtype=float)
    A, E = np.meshgrid(az, el)
    dirs_s = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1)
    dirs_s = dirs_s.reshape(-1, 3)
    dirs = dirs_s @ R.T
    n = dirs.shape[0]
    geomgroup = np.zeros(6, dtype=np.uint8)
    geomgroup[list(groups)] = 1
    geomid = np.zeros(n, dtype=np.int32)
    dist = np.zeros(n)
    mujoco.mj_multiRay(m, k, origin, dirs.reshape(-1).copy(), geomgroup, True, -1,
                       geomid, dist, None, n, p.max_range_m)
    hit = (dist >= 0.0) & (dist <= p.max_range_m)
    rng_noise = rng.normal(0.0, p.range_noise_m, n)
    r = np.clip(dist + rng_noise, 0.0, None)
    pts = origin + dirs * r[:, None]
    return PointCloud(t=t, origin_world=origin, points_world=pts[hit])
