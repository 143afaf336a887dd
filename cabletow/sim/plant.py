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
"""

from __future__ import annotations

import collections
import math
import time as _wallclock
from dataclasses import dataclass, field

import mujoco
import numpy as np

from cabletow.models import a1
from cabletow.models.physics import GRAVITY_M_S2
from cabletow.sim import world as W
from cabletow.types import LowCommand, LowState, QuadrotorState

# ------------------------------------------------------------------------------- params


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

    cable_force_window_s: float = 0.01
    """The cables' tension and force in ground truth are their means over this last stretch of
    physics steps [s] (the impulse over it divided by it). On a sliding payload the limit
    constraint's force rings at 70-200 Hz (MuJoCo's contact solver at 1 ms steps; it does not
    move the 12 kg robot measurably), and a single step's value aliases that ringing into the
    100 Hz ground truth as if it were a real force. 0: the last step's value."""


@dataclass(frozen=True)
class PlantParams:
    world: W.WorldParams = field(default_factory=W.WorldParams)
    low_level: LowLevelParams = field(default_factory=LowLevelParams)
    imu: ImuParams = field(default_factory=ImuParams)
    lidar: LidarParams = field(default_factory=LidarParams)
    disturbances: DisturbanceParams = field(default_factory=DisturbanceParams)
    failure: FailureParams = field(default_factory=FailureParams)
    truth: TruthParams = field(default_factory=TruthParams)


# ------------------------------------------------------------------------------- outputs
@dataclass(frozen=True)
class BodyTruth:
    p_world: np.ndarray
    """Body frame origin (for the quadruped trunk: base link origin), world [m] (3,)."""
    quat_wxyz: np.ndarray
    """Orientation body->world [-] (4,)."""
    v_world: np.ndarray
    """Linear velocity of the body frame origin, world [m/s] (3,)."""
    omega_body: np.ndarray
    """Angular velocity, body frame [rad/s] (3,)."""


@dataclass(frozen=True)
class CableTruth:
    length_m: float
    """Straight-line distance between the cable's end sites [m]."""
    rest_length_m: float
    """Cable length L [m] (taut at L)."""
    taut: bool
    """True when the cable's limit constraint carries force."""
    tension_n: float
    """Tension magnitude [N] (>= 0; 0 when slack)."""
    force_on_robot_world_n: np.ndarray
    """Force the cable exerts on the robot, world [N] (3,) (points towards the payload)."""
    force_on_payload_world_n: np.ndarray
    """Force the cable exerts on the payload, world [N] (3,)."""
    robot_end_world_m: np.ndarray
    payload_end_world_m: np.ndarray


@dataclass(frozen=True)
class GroundTruth:
    t: float
    """Time [s]."""
    quadruped_trunk: BodyTruth
    quadruped_com_world_m: np.ndarray
    """A1 centre of mass, world [m] (3,)."""
    quadruped_com_vel_world_m_s: np.ndarray
    """A1 centre-of-mass velocity, world [m/s] (3,)."""
    quadrotor: BodyTruth
    payload: BodyTruth
    """Payload body frame (box centre)."""
    cable_quadruped: CableTruth
    cable_quadrotor: CableTruth
    foot_contact: np.ndarray
    """(4,) bool, Unitree order."""
    foot_force_world_n: np.ndarray
    """(4, 3) ground reaction force on each foot, world [N]."""
    quadrotor_landed: bool
    motor_mode: str
    """"hold" (stand-up before the first command), "normal" or "damping"."""
    added_mass_present: bool
    payload_mass_kg: float
    """Current payload mass including any added mass [kg]."""
    push_force_world_n: np.ndarray
    """Push currently acting on the A1 trunk, world [N] (3,)."""
    wind_velocity_world_m_s: np.ndarray
    wind_force_world_n: np.ndarray
    """Drag force on the quadrotor, world [N] (3,)."""
    quadruped_fell: bool
    """The A1 has fallen (trunk tilt or trunk contact, see FailureParams); latched."""
    quadrotor_crashed: bool
    """The quadrotor has flipped or hit something fast; latched."""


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


# ------------------------------------------------------------------------------- pure parts
def motor_torque(
    mode: str,
    cmd: LowCommand | None,
    q: np.ndarray,
    dq: np.ndarray,
    p: LowLevelParams,
) -> np.ndarray:
    """Motor torques [N·m] (12,), Unitree order, of the A1 drivers in ``mode``
    ("normal": Unitree PD law with ``cmd``; "hold": PD to the stand posture; "damping"),
    derated near the speed limit and clamped to ±MOTOR_TORQUE_LIMIT_NM. Non-finite results
    fall back to damping."""
    if mode == "normal" and cmd is not None:
        tau = cmd.tau_ff + cmd.kp * (cmd.q_des - q) + cmd.kd * (cmd.dq_des - dq)
    elif mode == "hold":
        tau = p.hold_kp_nm_rad * (a1.STAND_JOINT_POSITIONS_RAD - q) - p.hold_kd_nm_s_rad * dq
    else:
        tau = -p.damping_kd_nm_s_rad * dq
    if not np.isfinite(tau).all():
        tau = -p.damping_kd_nm_s_rad * np.nan_to_num(dq)
    lim = a1.MOTOR_TORQUE_LIMIT_NM
    speed = np.abs(dq)
    if speed.max() > p.derate_start_rad_s:
        span = max(p.velocity_limit_rad_s - p.derate_start_rad_s, 1e-9)
        avail = lim * np.clip((p.velocity_limit_rad_s - speed) / span, 0.0, 1.0)
        tau = np.where(tau * dq > 0.0, np.clip(tau, -avail, avail), tau)
    return np.clip(tau, -lim, lim)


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


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def cable_tension(m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex, name: str) -> float:
    """Tension of cable ``name`` in the last step [N] (pull only; 0 when slack or non-finite):
    a rigid cable's tendon limit-constraint force in ``d.efc_force``; an elastic one's spring
    and damper, k (l - L) + c dl/dt beyond its length L, at the state the step's forces were
    computed at (``d.ten_length``, ``d.ten_velocity``)."""
    tid = idx.cable_tendons[name]
    if m.tendon_limited[tid]:
        n = d.nefc
        rows = (d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON) & (d.efc_id[:n] == tid)
        tension = float(np.sum(np.maximum(d.efc_force[:n][rows], 0.0)))
    else:
        stretch = float(d.ten_length[tid]) - float(m.tendon_lengthspring[tid, 1])
        tension = 0.0 if stretch <= 0.0 else max(0.0, float(m.tendon_stiffness[tid]) * stretch
                                                  + float(m.tendon_damping[tid]) * float(d.ten_velocity[tid]))
    return tension if math.isfinite(tension) else 0.0


def rest_length(m: mujoco.MjModel, tid: int) -> float:
    """Length L of a cable tendon [m]: where its limit or its spring's dead band ends."""
    return float(m.tendon_range[tid, 1] if m.tendon_limited[tid] else m.tendon_lengthspring[tid, 1])


def cable_direction(kin: mujoco.MjData, idx: W.WorldIndex, name: str
                    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(robot end, payload end, length [m], unit vector robot -> payload) of cable ``name``
    from the end sites in ``kin``, world [m]."""
    s_robot, s_payload = idx.cable_sites[name]
    a, b = kin.site_xpos[s_robot].copy(), kin.site_xpos[s_payload].copy()
    diff = b - a
    length = float(np.linalg.norm(diff))
    return a, b, length, (diff / length if length > 1e-9 else np.zeros(3))


def cable_truth(m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex, name: str,
                kin: mujoco.MjData | None = None, mean_tension_n: float | None = None) -> CableTruth:
    """True state of cable ``name``: tension (:func:`cable_tension`, last step, or
    ``mean_tension_n``, its mean over a window of steps: :class:`TruthParams`) and force
    along the cable; length, ends and direction from ``kin`` (default ``d``), taut from the
    last step."""
    kin = d if kin is None else kin
    a, b, length, u = cable_direction(kin, idx, name)
    tension = cable_tension(m, d, idx, name)
    taut = tension > 0.0
    if mean_tension_n is not None:
        tension = mean_tension_n
    f = tension * u
    return CableTruth(
        length_m=length, rest_length_m=rest_length(m, idx.cable_tendons[name]),
        taut=taut, tension_n=tension, force_on_robot_world_n=f, force_on_payload_world_n=-f,
        robot_end_world_m=a, payload_end_world_m=b,
    )


# ------------------------------------------------------------------------------- plant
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
        self._rng_imu, self._rng_lidar, self._rng_wind = (np.random.default_rng(s)
                                                         for s in ss.spawn(3))
        ip = params.imu
        self._gyro_bias = self._rng_imu.normal(0.0, ip.gyro_bias_rad_s, 3)
        self._accel_bias = self._rng_imu.normal(0.0, ip.accel_bias_m_s2, 3)
        self._gust = np.zeros(2)
        self._pushes: list[Push] = list(params.disturbances.pushes)
        self._cmd: LowCommand | None = None
        self._cmd_time_s = -math.inf
        self._motor_mode = "hold" if params.low_level.hold_stand_until_first_command else "damping"
        self._added = False
        self.fell = False
        """The A1 has fallen (latched)."""
        self.crashed = False
        """The quadrotor has crashed (latched)."""
        self._push_now = np.zeros(3)
        self._wind_now = np.zeros(3)
        self._wind_force_now = np.zeros(3)
        self._kin_time = -1.0
        self._m_payload0 = float(self.model.body_mass[self.idx.payload_body])
        # per cable, the tension of each of the last TruthParams.cable_force_window_s of
        # physics steps [N]
        n_window = max(1, round(params.truth.cable_force_window_s / self.timestep_s))
        self._cable_steps = {name: collections.deque(maxlen=n_window)
                             for name in (W.CABLE_QUADRUPED, W.CABLE_QUADROTOR)}
        cp = params.world.cable
        self._cable_damping = {} if cp.model != "elastic" else {
            self.idx.cable_tendons[W.CABLE_QUADRUPED]: cp.quadruped_damping_n_s_m,
            self.idx.cable_tendons[W.CABLE_QUADROTOR]: cp.quadrotor_damping_n_s_m}
        """Elastic cables: tendon id -> its damping while taut [N·s/m]."""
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
            d.ctrl[idx.motor_actuators] = motor_torque(
                self._motor_mode, self._cmd, q, dq, self.params.low_level)
            self._apply_disturbances(t)
            self._damp_taut_cables()
            mujoco.mj_step(m, d)
            self._record_cable_forces()
            self._advance_gust()
            self._check_failures()
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise FloatingPointError(f"physics diverged at t={d.time:.4f} s (non-finite state)")

    def _damp_taut_cables(self) -> None:
        """An elastic cable's damper acts only while it is taut (a slack line damps nothing):
        MuJoCo's tendon damping is switched on for the step when the cable was beyond its
        length at the last step's state (1 ms earlier)."""
        m, d = self.model, self.data
        for tid, c in self._cable_damping.items():
            m.tendon_damping[tid] = c if d.ten_length[tid] > m.tendon_lengthspring[tid, 1] else 0.0

    def _record_cable_forces(self) -> None:
        """Append this step's cable tensions."""
        for name, steps in self._cable_steps.items():
            steps.append(cable_tension(self.model, self.data, self.idx, name))

    def _cable_mean(self, name: str) -> float | None:
        """Mean tension of cable ``name`` over the window [N] (None before the first step)."""
        steps = self._cable_steps[name]
        return sum(steps) / len(steps) if steps else None

    def _check_failures(self) -> None:
        d, idx, fp = self.data, self.idx, self.params.failure
        if not self.fell:
            qr = idx.qpos_root
            w, x, y, z = d.qpos[qr + 3:qr + 7]
            if 1.0 - 2.0 * (x * x + y * y) < math.cos(math.radians(fp.fall_tilt_deg)):
                self.fell = True
            elif d.qpos[qr + 2] < fp.fall_check_height_m and self._touches(idx.trunk_geoms):
                self.fell = True
        if not self.crashed:
            qa, da = idx.qpos_quadrotor, idx.dof_quadrotor
            w, x, y, z = d.qpos[qa + 3:qa + 7]
            if 1.0 - 2.0 * (x * x + y * y) < math.cos(math.radians(fp.crash_tilt_deg)):
                self.crashed = True
            elif (np.linalg.norm(d.qvel[da:da + 3]) > fp.crash_speed_m_s
                  and self._touches(np.array([idx.quadrotor_geom]))):
                self.crashed = True

    def _touches(self, geoms: np.ndarray) -> bool:
        d = self.data
        n = d.ncon
        if n == 0:
            return False
        return bool(np.isin(d.contact.geom1[:n], geoms).any()
                    or np.isin(d.contact.geom2[:n], geoms).any())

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
        d, idx, ip, rng = self.data, self.idx, self.params.imu, self._rng_imu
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
        f_world = self._foot_forces_world()
        fn = np.maximum(f_world[:, 2] + rng.normal(0.0, ip.foot_force_noise_n, 4), 0.0)
        return LowState(
            t=self.time, imu_quat_wxyz=quat / np.linalg.norm(quat), imu_gyro=gyro,
            imu_accel=accel, q=q, dq=dq, tau_est=d.actuator_force[idx.motor_actuators].copy(),
            foot_force=fn,
        )

    def _foot_forces_world(self) -> np.ndarray:
        """(4, 3) contact force from the ground on each foot, world [N] (last step)."""
        m, d = self.model, self.data
        feet = {int(g): i for i, g in enumerate(self.idx.foot_geoms)}
        out = np.zeros((4, 3))
        f6 = np.zeros(6)
        for k in range(d.ncon):
            c = d.contact[k]
            if c.efc_address < 0:
                continue
            for g, sign in ((c.geom1, -1.0), (c.geom2, 1.0)):
                if g in feet:
                    mujoco.mj_contactForce(m, d, k, f6)
                    # contact frame rows: normal (from geom1 to geom2), tangents; force on geom2
                    frame = c.frame.reshape(3, 3)
                    out[feet[g]] += sign * (frame.T @ f6[:3])
        return out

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
        b = self._body_truth(self.idx.qpos_quadrotor, self.idx.dof_quadrotor)
        return QuadrotorState(t=self.time, p_world=b.p_world, v_world=b.v_world,
                              quat_wxyz=b.quat_wxyz, omega_body=b.omega_body,
                              landed=self._quadrotor_landed())

    def _quadrotor_landed(self) -> bool:
        """In contact with anything, or its box's underside within ``world.LANDED_DISTANCE_M``
        of the surface below (a vertical ray from its centre)."""
        g = self.idx.quadrotor_geom
        d = self.data
        n = d.ncon
        if n and (np.any(d.contact.geom1[:n] == g) or np.any(d.contact.geom2[:n] == g)):
            return True
        k = self._current_kinematics()
        geomid = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(self.model, k, k.xpos[self.idx.quadrotor_body].copy(),
                             np.array([0.0, 0.0, -1.0]), None, True,
                             self.idx.quadrotor_body, geomid)
        half_height = 0.5 * self.params.world.quadrotor.body_size_m[2]
        return bool(0.0 <= dist < half_height + W.LANDED_DISTANCE_M)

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
                   params: LidarParams | None = None) -> PoseMeasurement:
        """Noisy pose + velocity of ``robot`` ("quadruped": trunk; "quadrotor": body) as
        lidar-inertial odometry would report it. ``rng``/``params`` default to the plant's
        lidar RNG and parameters. Rate and latency are the caller's business."""
        rng = self._rng_lidar if rng is None else rng
        p = self.params.lidar if params is None else params
        if robot == "quadruped":
            b = self._body_truth(self.idx.qpos_root, self.idx.dof_root)
        elif robot == "quadrotor":
            b = self._body_truth(self.idx.qpos_quadrotor, self.idx.dof_quadrotor)
        else:
            raise ValueError(f"robot must be 'quadruped' or 'quadrotor', not {robot!r}")
        quat = _quat_mul(b.quat_wxyz, _small_rotation_quat(
            rng.normal(0.0, p.orientation_noise_rad, 3)))
        return PoseMeasurement(
            t=self.time,
            p_world=b.p_world + rng.normal(0.0, p.position_noise_m, 3),
            quat_wxyz=quat / np.linalg.norm(quat),
            v_world=b.v_world + rng.normal(0.0, p.velocity_noise_m_s, 3),
        )

    def point_cloud(self, robot: str, rng: np.random.Generator | None = None,
                    params: LidarParams | None = None) -> PointCloud:
        """Ring(s) of rays from ``robot``'s lidar site (sensor frame = body frame), casting
        against the geom groups the robot sees (never its own bodies); hits within
        ``max_range_m`` in the world frame, with range noise."""
        rng = self._rng_lidar if rng is None else rng
        p = self.params.lidar if params is None else params
        if robot == "quadruped":
            elev, groups = p.quadruped_elevations_rad, p.quadruped_visible_groups
        elif robot == "quadrotor":
            elev, groups = p.quadrotor_elevations_rad, p.quadrotor_visible_groups
        else:
            raise ValueError(f"robot must be 'quadruped' or 'quadrotor', not {robot!r}")
        k = self._current_kinematics()
        sid = self.idx.lidar_sites[robot]
        origin = k.site_xpos[sid].copy()
        R = k.site_xmat[sid].reshape(3, 3)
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
        mujoco.mj_multiRay(self.model, k, origin, dirs.reshape(-1).copy(), geomgroup, True, -1,
                           geomid, dist, None, n, p.max_range_m)
        hit = (dist >= 0.0) & (dist <= p.max_range_m)
        rng_noise = rng.normal(0.0, p.range_noise_m, n)
        r = np.clip(dist + rng_noise, 0.0, None)
        pts = origin + dirs * r[:, None]
        return PointCloud(t=self.time, origin_world=origin, points_world=pts[hit])

    # ----------------------------------------------------------------------- disturbances
    def add_push(self, push: Push) -> None:
        """Schedule another push on the A1 trunk (e.g. a fault injected at run time)."""
        self._pushes.append(push)

    def push_force(self, t: float) -> np.ndarray:
        """Total push force on the trunk at time ``t`` [s], world [N] (3,)."""
        f = np.zeros(3)
        for p in self._pushes:
            if p.start_s <= t < p.start_s + p.duration_s:
                f += np.asarray(p.force_world_n, dtype=float)
        return f

    def wind_velocity(self) -> np.ndarray:
        """Current wind velocity (mean + gust), world [m/s] (3,)."""
        w = self.params.disturbances.wind
        mean = w.mean_speed_m_s * np.array([math.cos(w.direction_rad), math.sin(w.direction_rad)])
        return np.array([*(mean + self._gust), 0.0])

    def _advance_gust(self) -> None:
        w = self.params.disturbances.wind
        if w.gust_std_m_s <= 0.0:
            return
        dt = self.timestep_s
        a = math.exp(-dt / w.gust_time_constant_s)
        self._gust = a * self._gust + w.gust_std_m_s * math.sqrt(1 - a * a) * \
            self._rng_wind.normal(0.0, 1.0, 2)

    def _apply_disturbances(self, t: float) -> None:
        d, idx, dp = self.data, self.idx, self.params.disturbances
        if not self._added and dp.added_mass_kg > 0.0 and t >= dp.added_at_s:
            self._add_mass(dp.added_mass_kg)
        self._push_now = self.push_force(t)
        d.xfrc_applied[idx.trunk_body] = [*self._push_now, 0.0, 0.0, 0.0]
        self._wind_now = self.wind_velocity()
        v = d.qvel[idx.dof_quadrotor:idx.dof_quadrotor + 3]
        v_rel = self._wind_now - v
        self._wind_force_now = dp.wind.drag_coeff_n_s2_m2 * np.linalg.norm(v_rel) * v_rel
        d.xfrc_applied[idx.quadrotor_body] = [*self._wind_force_now, 0.0, 0.0, 0.0]

    def _add_mass(self, mass_kg: float) -> None:
        """Rigidly attach ``mass_kg`` on top of the payload: the payload body's mass, CoM and
        inertia become those of the composite; model constants are recomputed."""
        m, b = self.model, self.idx.payload_body
        pp = self.params.world.payload
        mass, ipos, inertia = W.payload_inertial(pp, mass_kg)
        m.body_mass[b] = mass
        m.body_ipos[b] = ipos
        m.body_inertia[b] = inertia
        scratch = mujoco.MjData(m)
        mujoco.mj_setConst(m, scratch)
        m.geom_rgba[self.idx.added_mass_geom, 3] = 1.0
        self._added = True

    # ----------------------------------------------------------------------- ground truth
    def _body_truth(self, qadr: int, dadr: int) -> BodyTruth:
        d = self.data
        return BodyTruth(
            p_world=d.qpos[qadr:qadr + 3].copy(),
            quat_wxyz=d.qpos[qadr + 3:qadr + 7].copy(),
            v_world=d.qvel[dadr:dadr + 3].copy(),
            omega_body=d.qvel[dadr + 3:dadr + 6].copy(),
        )

    def ground_truth(self) -> GroundTruth:
        """Everything the metrics and the observers' checks need, at :attr:`time`."""
        m, idx = self.model, self.idx
        k = self._current_kinematics()
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacSubtreeCom(m, k, jac, idx.root_body)
        f_feet = self._foot_forces_world()
        return GroundTruth(
            t=self.time,
            quadruped_trunk=self._body_truth(idx.qpos_root, idx.dof_root),
            quadruped_com_world_m=k.subtree_com[idx.root_body].copy(),
            quadruped_com_vel_world_m_s=jac @ self.data.qvel,
            quadrotor=self._body_truth(idx.qpos_quadrotor, idx.dof_quadrotor),
            payload=self._body_truth(idx.qpos_payload, idx.dof_payload),
            cable_quadruped=cable_truth(m, self.data, idx, W.CABLE_QUADRUPED, k,
                                        self._cable_mean(W.CABLE_QUADRUPED)),
            cable_quadrotor=cable_truth(m, self.data, idx, W.CABLE_QUADROTOR, k,
                                        self._cable_mean(W.CABLE_QUADROTOR)),
            foot_contact=f_feet[:, 2] > 0.0,
            foot_force_world_n=f_feet,
            quadrotor_landed=self._quadrotor_landed(),
            motor_mode=self._motor_mode,
            added_mass_present=self._added,
            payload_mass_kg=float(m.body_mass[idx.payload_body]),
            push_force_world_n=self._push_now.copy(),
            wind_velocity_world_m_s=self._wind_now.copy(),
            wind_force_world_n=self._wind_force_now.copy(),
            quadruped_fell=self.fell,
            quadrotor_crashed=self.crashed,
        )


# ------------------------------------------------------------------------------- checks
def stand_hold_command(t: float, kp: float = 60.0, kd: float = 2.0) -> LowCommand:
    """A PD hold of the stand posture (kp [N·m/rad], kd [N·m·s/rad]) as a LowCommand."""
    return LowCommand(t=t, q_des=a1.STAND_JOINT_POSITIONS_RAD.copy(), kp=np.full(12, kp),
                      kd=np.full(12, kd))


def bench_sim_step(n_steps: int = 2000, seed: int = 0) -> dict:
    """Wall time of one 1 ms physics step of the full world (A1 PD-holding its stance, the
    quadrotor at m·g thrust, payload on the floor, wall + blocks terrain) [µs] (p50/p99; also
    the thread's CPU time cpu_p50/cpu_p99, which ignores preemption by other processes), and
    the real-time factor (sim time / wall time) of that loop."""
    wp = W.WorldParams(terrain="blocks", walls=(W.Wall(),))
    plant = Plant(wp, seed)
    qm = wp.quadrotor
    plant.apply_quadrotor_wrench(qm.mass_kg * GRAVITY_M_S2, np.zeros(3))
    times = np.zeros(n_steps)
    cpu = np.zeros(n_steps)
    for i in range(n_steps):
        if i % 2 == 0:
            plant.apply_low_command(stand_hold_command(plant.time))
        c0 = _wallclock.thread_time_ns()
        t0 = _wallclock.perf_counter_ns()
        plant.step(1)
        times[i] = (_wallclock.perf_counter_ns() - t0) * 1e-3
        cpu[i] = (_wallclock.thread_time_ns() - c0) * 1e-3
    total_s = times.sum() * 1e-6
    return {
        "p50": float(np.percentile(times, 50)), "p99": float(np.percentile(times, 99)),
        "unit": "us", "timestep_s": plant.timestep_s, "n_steps": n_steps,
        "cpu_p50": float(np.percentile(cpu, 50)), "cpu_p99": float(np.percentile(cpu, 99)),
        "realtime_factor": float(n_steps * plant.timestep_s / total_s),
        "world": "A1 + quadrotor + payload + 2 cables + wall + blocks",
        "nv": int(plant.model.nv), "ngeom": int(plant.model.ngeom),
    }


def mass_inertia_agreement() -> dict:
    """A1 total mass [kg] and the floating-base composite inertia (the 6x6 top-left block of
    the joint-space mass matrix at the stand posture, base at identity) in MuJoCo vs
    pinocchio (same URDF); also the max abs difference over the whole 18x18 mass matrix."""
    import pinocchio as pin

    wp = W.WorldParams()
    m, idx = W.build_model(wp)
    d = mujoco.MjData(m)
    d.qpos[:] = W.initial_qpos(m, idx)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    dofs = np.concatenate([np.arange(idx.dof_root, idx.dof_root + 6), idx.joint_dof])
    M_mj = M[np.ix_(dofs, dofs)]
    mass_mj = float(m.body_subtreemass[idx.root_body])

    pm = pin.buildModelFromUrdf(str(a1.urdf_path()), pin.JointModelFreeFlyer())
    pd = pm.createData()
    q = pin.neutral(pm)
    q[2] = W.stand_trunk_height_m()
    q[7:] = a1.unitree_to_pin(a1.STAND_JOINT_POSITIONS_RAD)
    M_pin = pin.crba(pm, pd, q)
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    order = np.concatenate([np.arange(6), 6 + a1.UNITREE_TO_PIN])  # pin dofs in Unitree order
    M_pin_u = M_pin[np.ix_(order, order)]
    mass_pin = float(sum(inert.mass for inert in pm.inertias))
    return {
        "mass_mujoco_kg": mass_mj,
        "mass_pinocchio_kg": mass_pin,
        "base_inertia_mujoco": M_mj[:6, :6].tolist(),
        "base_inertia_pinocchio": M_pin_u[:6, :6].tolist(),
        "base_block_max_abs_diff": float(np.max(np.abs(M_mj[:6, :6] - M_pin_u[:6, :6]))),
        "full_mass_matrix_max_abs_diff": float(np.max(np.abs(M_mj - M_pin_u))),
    }
