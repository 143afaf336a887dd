"""Parameters of the emulated PX4 (the sim plant's autopilot), by PX4's own parameter names, and
the telemetry streams it sends by default (PX4's rates for an onboard-mode link)."""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from cabletow.quadrotor import px4_protocol as proto
from cabletow.quadrotor.px4_protocol import MODE_LAND, MODE_LOITER, MODE_OFFBOARD, MODE_POSCTL
from cabletow.sim.px4_emulator_estimator import EstimatorErrorParams

DEFAULT_STREAMS_HZ = (
    ("HEARTBEAT", 1.0),
    ("HIGHRES_IMU", 50.0),
    ("ATTITUDE_QUATERNION", 50.0),
    ("ATTITUDE", 100.0),
    ("LOCAL_POSITION_NED", 30.0),
    ("EXTENDED_SYS_STATE", 5.0),
)
STREAM_IDS = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "HIGHRES_IMU": mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
}
"""The streams, in the order a poll sends those due together: the pose last. A lockstep client
(px4_link in simulation) takes a tick's ATTITUDE_QUATERNION and LOCAL_POSITION_NED as that
tick's telemetry being complete, so everything else of the tick must already be on the wire."""
SUPPORTED_MODES = (MODE_POSCTL, MODE_OFFBOARD, MODE_LOITER, MODE_LAND)
REQUIRED_PARAMS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: 1,      # param1 arm; param2 (force magic) optional
    mavlink.MAV_CMD_DO_SET_MODE: 2,               # base mode, main mode; param3 (sub mode) optional
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: 2,      # message id, interval
}
"""Leading parameters each supported COMMAND_LONG needs finite; the rest may be NaN (unused)."""


@dataclass(frozen=True)
class Px4EmulatorParams:
    """Parameters of the emulated autopilot (PX4 parameter names in the docs)."""

    system_id: int = 1
    """MAVLink system id of the vehicle."""
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    """MAVLink component id of the autopilot (1)."""
    hover_throttle: float = 0.5
    """MPC_THR_HOVER: throttle [0..1] that hovers ``model.mass_kg``; fixes the thrust curve."""
    idle_throttle: float = 0.05
    """Throttle while armed on the ground in HOLD/LAND (MPC_THR_MIN-like) [0..1]."""
    # body-rate controller: torque = J (P e + I ∫e - D d(omega)/dt), per FLU axis
    rate_p_1_s: tuple[float, float, float] = (20.0, 20.0, 10.0)
    """Rate P gain [1/s] (angular acceleration per rate error)."""
    rate_i_1_s2: tuple[float, float, float] = (10.0, 10.0, 5.0)
    """Rate I gain [1/s^2]."""
    rate_d: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Rate D gain on the measured angular acceleration [-]."""
    rate_integrator_limit_rad_s2: tuple[float, float, float] = (20.0, 20.0, 10.0)
    """|I term| limit [rad/s^2]."""
    max_torque_nm: tuple[float, float, float] = (2.0, 2.0, 0.4)
    """Body torque limits [N·m]."""
    rate_control_period_s: float = 0.0
    """Run the rate loop when this long has passed since its last run [s]; 0 = every update."""
    # attitude and position control (HOLD / POSCTL / AUTO.LAND)
    att_p_1_s: tuple[float, float, float] = (6.5, 6.5, 2.8)
    """MC_ROLL_P, MC_PITCH_P, MC_YAW_P: rate setpoint per attitude error [1/s]."""
    pos_p_xy_1_s: float = 0.95
    """MPC_XY_P [1/s]."""
    pos_p_z_1_s: float = 1.0
    """MPC_Z_P [1/s]."""
    vel_p_xy_1_s: float = 1.8
    """MPC_XY_VEL_P_ACC [1/s]."""
    vel_p_z_1_s: float = 4.0
    """MPC_Z_VEL_P_ACC [1/s]."""
    vel_i_xy_1_s2: float = 0.4
    """MPC_XY_VEL_I_ACC [1/s^2]."""
    vel_i_z_1_s2: float = 2.0
    """MPC_Z_VEL_I_ACC [1/s^2]."""
    vel_integrator_limit_m_s2: float = 4.0
    """|velocity I term| limit [m/s^2]."""
    vel_max_xy_m_s: float = 2.0
    """MPC_XY_VEL_MAX [m/s]."""
    vel_max_up_m_s: float = 1.0
    """MPC_Z_VEL_MAX_UP [m/s]."""
    vel_max_down_m_s: float = 1.0
    """MPC_Z_VEL_MAX_DN [m/s]."""
    max_tilt_rad: float = 0.6
    """MPC_TILTMAX_AIR [rad]."""
    land_speed_m_s: float = 0.7
    """MPC_LAND_SPEED: AUTO.LAND descent rate [m/s]."""
    # commander
    offboard_loss_timeout_s: float = 1.0
    """COM_OF_LOSS_T: no setpoint for longer than this in OFFBOARD => failsafe [s]."""
    offboard_loss_action: str = "hold"
    """COM_OBL_RC_ACT: "hold" (AUTO.LOITER, position hold) or "land" (AUTO.LAND)."""
    offboard_signal_window_s: float = 0.5
    """Window over which the setpoint rate is measured for entering OFFBOARD [s]."""
    offboard_min_rate_hz: float = 2.0
    """OFFBOARD is entered/armed-into only with a setpoint rate above this [Hz]."""
    arm_max_tilt_rad: float = 0.5
    """Arming is denied above this tilt [rad]."""
    disarm_land_s: float = 2.0
    """COM_DISARM_LAND: auto-disarm this long after landing [s]."""
    disarm_preflight_s: float = 10.0
    """COM_DISARM_PRFLT: auto-disarm if not taken off this long after arming [s]."""
    takeoff_thrust_ratio: float = 1.0
    """Land detector: thrust above this fraction of the weight => in air [-]."""
    landed_max_thrust_ratio: float = 0.7
    """Land detector: thrust below this fraction of the weight ... [-]"""
    landed_max_vz_m_s: float = 0.25
    """... and |vertical speed| below this ... [m/s]"""
    landed_time_s: float = 0.3
    """... for this long => landed [s]."""
    max_dt_s: float = 0.02
    """Controller time steps are clamped to [0, max_dt_s] [s]."""
    stream_rates_hz: tuple[tuple[str, float], ...] = DEFAULT_STREAMS_HZ
    """Default telemetry streams (name, rate [Hz])."""
    # the vehicle's imperfections (the defaults here: a perfect vehicle; the sim plant sets the
    # scenario's ``px4.*``, see :func:`cabletow.sim.scenarios.px4_emulator_params`)
    estimator: EstimatorErrorParams | None = None
    """Errors of the reported state (EKF2's output; :mod:`cabletow.sim.px4_emulator_estimator`);
    None: the plant's truth."""
    thrust_error: float = 0.0
    """The motors' thrust falls short of the thrust curve (the one ``hover_throttle`` fixes and
    px4_link assumes) by this fraction [-]: thrust = (1 - thrust_error) battery(t) curve(u)."""
    battery_sag_per_min: float = 0.0
    """Thrust lost per minute since power-on as the battery voltage sags, a fraction of the
    full-battery thrust [1/min]: battery(t) = 1 - battery_sag_per_min t / 60, at least 0.5."""
    seed: int = 0
    """Seed of the estimator's noise and drift."""


BATTERY_FLOOR = 0.5
"""The battery factor never drops below this [-]."""


def thrust_factor(t: float, thrust_error: float, battery_sag_per_min: float) -> float:
    """Delivered thrust / the thrust curve's at time ``t`` [s] since power-on:
    (1 - thrust_error) battery(t), battery(t) = max(1 - battery_sag_per_min t / 60, 0.5) [-]."""
    battery = max(1.0 - battery_sag_per_min * max(t, 0.0) / 60.0, BATTERY_FLOOR)
    return (1.0 - thrust_error) * battery


def true_hover_throttle(t: float, thrust_error: float, battery_sag_per_min: float,
                        hover_throttle: float, thrust_model_factor: float) -> float:
    """Throttle [0..1] that really hovers at ``t`` [s] when ``hover_throttle`` hovers on the
    curve of shape ``thrust_model_factor``: s(u) = s(h) / thrust_factor(t)."""
    s_h = proto.normalized_thrust(hover_throttle, thrust_model_factor)
    return proto.normalized_thrust_inverse(s_h / thrust_factor(t, thrust_error, battery_sag_per_min),
                                           thrust_model_factor)
