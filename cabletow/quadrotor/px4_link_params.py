"""Parameters of px4_link's logic (:class:`cabletow.quadrotor.px4_link.Px4LinkLogic`): MAVLink
ids, time-outs, request retries, the throttle curve and the hover-throttle calibration."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from cabletow.models.quadrotor import DEFAULT as DEFAULT_QUADROTOR
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadrotor.px4_protocol import thrust_model_factor_for_hover

DEFAULT_HOVER_THROTTLE = 0.5
"""Throttle that hovers the default quadrotor (PX4's MPC_THR_HOVER), the thrust curve's anchor."""
DEFAULT_THRUST_MODEL_FACTOR = thrust_model_factor_for_hover(
    DEFAULT_HOVER_THROTTLE,
    DEFAULT_QUADROTOR.mass_kg * GRAVITY_M_S2 / (4.0 * DEFAULT_QUADROTOR.rotor_max_thrust_n),
)
"""The thrust-curve shape k that hovers the default quadrotor's weight at ``DEFAULT_HOVER_THROTTLE``."""


@parameters
class Px4LinkParams:
    """Parameters of :class:`~cabletow.quadrotor.px4_link.Px4LinkLogic`."""

    system_id: int = param(1, UNITLESS, (1, 255))
    """Our MAVLink system id (same vehicle as the autopilot)."""
    component_id: int = param(mavlink.MAV_COMP_ID_ONBOARD_COMPUTER, UNITLESS, (1, 255))
    """Our MAVLink component id (191, onboard computer)."""
    peer_timeout_s: float = param(1.0, "s", (0.05, 60.0))
    """No autopilot HEARTBEAT for longer than this: link lost."""
    heartbeat_period_s: float = param(1.0, "s", (0.05, 10.0))
    """Period of our own HEARTBEAT."""
    setpoint_min_rate_hz: float = param(50.0, "Hz", (2.0, 1000.0))
    """SET_ATTITUDE_TARGET is sent on every new command and at least this often (PX4 leaves
    OFFBOARD below 2 Hz)."""
    command_timeout_s: float = param(0.1, "s", (1e-3, 5.0))
    """An MPC command older than this is stale: hover setpoint."""
    stale_land_s: float = param(2.0, "s", (0.0, 60.0))
    """A command stale for longer than this (airborne, offboard): request AUTO.LAND."""
    hover_throttle: float = param(DEFAULT_HOVER_THROTTLE, UNITLESS, (0.05, 0.95))
    """Initial throttle that hovers the vehicle (refined by calibration)."""
    thrust_model_factor: float = param(DEFAULT_THRUST_MODEL_FACTOR, UNITLESS, (0.0, 1.0))
    """Assumed thrust-curve shape k (THR_MDL_FAC) of the autopilot's throttle."""
    idle_throttle: float = param(0.05, UNITLESS, (0.0, 0.5))
    """Throttle sent while landed without a fresh command."""
    offboard_prestream_s: float = param(1.0, "s", (0.0, 10.0))
    """Stream setpoints at least this long before requesting OFFBOARD."""
    retry_initial_s: float = param(0.3, "s", (0.01, 10.0))
    """First retry delay of an unconfirmed arm/mode request."""
    retry_backoff: float = param(2.0, UNITLESS, (1.0, 10.0))
    """Retry delay multiplier per attempt."""
    retry_max_s: float = param(2.0, "s", (0.01, 60.0))
    """Largest retry delay."""
    max_attempts: int = param(8, UNITLESS, (1, 1000))
    """Attempts before a request is given up (counted in ``failed_requests``)."""
    calibration_time_constant_s: float = param(1.0, "s", (0.01, 100.0))
    """Low-pass time constant of the hover-throttle estimate (the take-off leaves ~3 s of free
    flight before the cable tightens)."""
    calibration_max_vz_m_s: float = param(0.6, "m/s", (0.0, 5.0))
    """Calibrate only while |vertical velocity| is below this (a climb or descent changes the
    rotors' inflow, so the thrust at a throttle; the take-off climbs at 0.5 m/s)."""
    calibration_max_tilt_rad: float = param(0.2, "rad", (0.0, 1.5))
    """Calibrate only while the tilt is below this."""
    calibration_max_rate_rad_s: float = param(0.5, "rad/s", (0.0, 10.0))
    """Calibrate only while |body rate| is below this."""
    calibration_max_disturbance_m_s2: float = param(3.0, "m/s^2", (0.0, 50.0))
    """Pause the calibration while the quadrotor observer's |tau_2^q| exceeds this (a pull: the
    towing cable's is ~8 m/s^2; it must exceed the thrust-model error tau_2^q also carries,
    0.1 g for a 10 % error, or a large error would never be calibrated)."""
    calibration_settled_max_disturbance_m_s2: float = param(0.5, "m/s^2", (0.0, 50.0))
    """The same gate once the estimate has settled (updated for 3 ``calibration_time_constant_s``:
    within 5 % of a step): the thrust error left in tau_2^q is then small, and a pull along the
    thrust axis under the first gate would be learned as a thrust error (a cable hanging almost
    straight down pulls ~3 m/s^2). Free flight in ``indoor`` shows |tau_2^q| <= 0.28 m/s^2 once
    settled."""
    calibration_max_pull_m_s2: float = param(0.4, "m/s^2", (0.0, 50.0))
    """Pause the calibration while tau_2^q's part off the thrust axis exceeds this (a cable
    pulling at an angle)."""
    hover_throttle_bounds: tuple[float, float] = param((0.15, 0.85), UNITLESS, (0.0, 1.0))
    """(lowest, highest) hover-throttle estimate the calibration may reach."""
    max_quat_norm_error: float = param(0.1, UNITLESS, (1e-6, 1.0))
    """Reject ATTITUDE_QUATERNION whose | |q| - 1 | exceeds this."""
    telemetry_rate_hz: float = param(100.0, "Hz", (1.0, 1000.0))
    """Rate asked for (MAV_CMD_SET_MESSAGE_INTERVAL) of ATTITUDE_QUATERNION, LOCAL_POSITION_NED and
    HIGHRES_IMU whenever the link comes up (PX4's onboard defaults, 50/30/50 Hz, are slower than a
    100 Hz MPC)."""
    use_autopilot_time: bool = param(True, UNITLESS)
    """Stamp the published state with the autopilot's sample time (else with ``t``; the shell's
    ``--clock host`` sets false)."""
    gravity_m_s2: float = param(GRAVITY_M_S2, "m/s^2", (9.7, 9.9))
    """|g|."""

    def __post_init__(self) -> None:
        lo, hi = self.hover_throttle_bounds
        if not lo <= hi:
            raise ValueError(f"hover_throttle_bounds ({lo:g}, {hi:g}): the lowest exceeds the highest")
