"""Parameters of the sim plant: the A1 motor drivers, sensor noise, disturbances, failure
detection and ground-truth measurement, gathered in :class:`PlantParams` together with the
world's :class:`~cabletow.sim.world.WorldParams`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cabletow.models import a1
from cabletow.sim import world as W


@dataclass(frozen=True)
class LowLevelParams:
    """The A1 motor drivers."""

    command_timeout_s: float = 0.05
    """No command for longer than this -> damping mode [s]."""
    damping_kd_nm_s_rad: float = 5.0
    """Damping-mode gain kd_damp [N·m·s/rad]."""
    velocity_limit_rad_s: float = a1.MOTOR_VELOCITY_LIMIT_RAD_S
    """Motor speed at which no more torque in the direction of motion is available [rad/s]."""
    derate_start_rad_s: float = 15.0
    """Above this speed the torque available in the direction of motion falls linearly to
    zero at ``velocity_limit_rad_s`` (torque-speed curve) [rad/s]."""
    hold_stand_until_first_command: bool = True
    """Before the first command ever arrives, hold the stand posture with a PD (the robot's
    stand-up routine); False = damping mode from the start."""
    hold_kp_nm_rad: float = 60.0
    """Stand-hold position gain [N·m/rad]."""
    hold_kd_nm_s_rad: float = 2.0
    """Stand-hold velocity gain [N·m·s/rad]."""


@dataclass(frozen=True)
class ImuParams:
    """Noise of the A1's IMU and foot sensors (white noise std per sample, bias std drawn
    once per run)."""

    gyro_noise_rad_s: float = 0.005
    gyro_bias_rad_s: float = 0.002
    accel_noise_m_s2: float = 0.05
    accel_bias_m_s2: float = 0.03
    orientation_noise_rad: float = 0.002
    """Small-angle noise on the reported orientation [rad]."""
    joint_position_noise_rad: float = 0.0
    joint_velocity_noise_rad_s: float = 0.0
    foot_force_noise_n: float = 1.0


@dataclass(frozen=True)
class LidarParams:
    """Lidar odometry pose noise and the ray pattern of the point cloud."""

    position_noise_m: float = 0.01
    """Std of the reported position, per axis [m]."""
    orientation_noise_rad: float = 0.005
    """Std of the reported orientation (small angle, per axis) [rad]."""
    velocity_noise_m_s: float = 0.02
    """Std of the reported linear velocity, per axis [m/s]."""
    n_azimuth: int = 120
    """Rays per elevation ring over 360° [-]."""
    quadruped_elevations_rad: tuple[float, ...] = (0.0, 0.15)
    """Elevation angles of the rings, sensor frame [rad] (positive = up)."""
    quadrotor_elevations_rad: tuple[float, ...] = (-0.1, 0.0)
    max_range_m: float = 6.0
    range_noise_m: float = 0.01
    """Std of each ray's range [m]."""
    quadruped_visible_groups: tuple[int, ...] = (W.GROUP_STATIC, W.GROUP_QUADROTOR, W.GROUP_PAYLOAD)
    """Geom groups the quadruped's lidar sees (never its own group 1)."""
    quadrotor_visible_groups: tuple[int, ...] = (W.GROUP_STATIC, W.GROUP_QUADRUPED, W.GROUP_PAYLOAD)
    """Geom groups the quadrotor's lidar sees (never its own group 2)."""


@dataclass(frozen=True)
class Push:
    """A constant force on the A1 trunk's centre of mass."""

    force_world_n: tuple[float, float, float]
    """Force, world [N]."""
    start_s: float
    """Onset [s]."""
    duration_s: float
    """Length [s]."""


@dataclass(frozen=True)
class WindParams:
    """Wind on the quadrotor: mean + Ornstein-Uhlenbeck gusts; quadratic drag."""

    mean_speed_m_s: float = 0.0
    """Mean horizontal wind speed [m/s]."""
    direction_rad: float = math.pi / 2
    """Direction the wind blows *towards*, angle from +x in the x-y plane [rad]."""
    gust_std_m_s: float = 0.0
    """Stationary std of the gust velocity per horizontal axis [m/s]."""
    gust_time_constant_s: float = 2.0
    """Correlation time of the gusts [s]."""
    drag_coeff_n_s2_m2: float = 0.03
    """F = c |v_rel| v_rel with v_rel = wind - v_quadrotor [N·s²/m²] (0.5 ρ Cd A)."""


@dataclass(frozen=True)
class DisturbanceParams:
    pushes: tuple[Push, ...] = ()
    wind: WindParams = field(default_factory=WindParams)
    added_mass_kg: float = 0.0
    """Mass put (rigidly) on top of the payload at ``added_at_s`` [kg] (0 = none)."""
    added_at_s: float = math.inf
    """Time the mass is added [s]."""


@dataclass(frozen=True)
class FailureParams:
    """When the ground truth declares a fall or a crash (both latch for the rest of the run)."""

    fall_tilt_deg: float = 60.0
    """A1 trunk tilt (angle of its z axis from vertical) counting as a fall [deg]."""
    fall_check_height_m: float = 0.2
    """Below this trunk height, a trunk contact with anything counts as a fall [m]."""
    crash_tilt_deg: float = 90.0
    """Quadrotor tilt counting as flipped [deg]."""
    crash_speed_m_s: float = 2.0
    """Touching anything faster than this counts as a crash [m/s]."""


@dataclass(frozen=True)
class TruthParams:
    """How ground truth is measured."""

    cable_force_window_s: float | None = None
    """The cables' tension and force in ground truth are their means over this last stretch of
    physics steps [s] (the impulse over it divided by it); 0: the last step's value. None: by
    the cable model (:data:`CABLE_FORCE_WINDOW_BY_MODEL_S`)."""

    def cable_force_window_for(self, cable_model: str) -> float:
        """The window [s] ground truth uses with cables of ``cable_model``."""
        if self.cable_force_window_s is not None:
            return self.cable_force_window_s
        return CABLE_FORCE_WINDOW_BY_MODEL_S[cable_model]


CABLE_FORCE_WINDOW_BY_MODEL_S: dict[str, float] = {"rigid": 0.01, "elastic": 0.0}
"""Ground truth's tension window per cable model [s]: the one closest to the tension band-limited
to the 100 Hz truth's 50 Hz Nyquist, at the truth's own stamp (an in-process quadruped tow,
``indoor``, 1 kHz tension over 6-14 s, against its ideal zero-phase 50 Hz low-pass sampled at
100 Hz). Rigid: a limit constraint's force rings at 50-500 Hz (7.8 N RMS there, on a 21.6 N
mean), which a single step aliases into the truth (7.8 N RMS from the band-limited tension); the
10 ms mean (zeros at every multiple of 100 Hz) leaves 2.5 N.
Elastic: a spring's force has 0.08 N RMS above 50 Hz; the last step is 0.05 N RMS from the
band-limited tension, a 10 ms mean 0.75 N (its 4.5 ms lag on the trot's 5 N at 3-6 Hz)."""


@dataclass(frozen=True)
class PlantParams:
    world: W.WorldParams = field(default_factory=W.WorldParams)
    low_level: LowLevelParams = field(default_factory=LowLevelParams)
    imu: ImuParams = field(default_factory=ImuParams)
    lidar: LidarParams = field(default_factory=LidarParams)
    disturbances: DisturbanceParams = field(default_factory=DisturbanceParams)
    failure: FailureParams = field(default_factory=FailureParams)
    truth: TruthParams = field(default_factory=TruthParams)

