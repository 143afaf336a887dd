"""Physical plausibility of received messages: the last line against garbled payloads.

LCM carries no checksum, so a payload with a few bytes flipped still decodes when its
fingerprint and length survive. The values then betray it: a quaternion that is no longer
unit, a joint angle of 40 rad, a velocity of 3000 m/s. :func:`check` rejects a message whose
fields leave the bounds below (generous for any real motion of these robots), counted as
``out_of_range`` like a non-finite value. The bounds are per type and field, in the fields'
units (``lcmtypes/``); a field not listed is bounded only by ``wire.MAX_ABS_VALUE``.
"""

from __future__ import annotations

import math
from typing import Any

QUAT_NORM_TOL = 1e-3
"""|‖q‖ - 1| beyond this: not a rotation [-]."""

# type name -> field -> (low, high), per element
BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "low_state_t": {"imu_gyro": (-100.0, 100.0), "imu_accel": (-300.0, 300.0), "q": (-7.0, 7.0),
                    "dq": (-200.0, 200.0), "tau_est": (-200.0, 200.0), "foot_force": (-100.0, 3000.0)},
    "low_cmd_t": {"tau_ff": (-200.0, 200.0), "q_des": (-7.0, 7.0), "dq_des": (-200.0, 200.0),
                  "kp": (0.0, 1000.0), "kd": (0.0, 100.0)},
    "base_state_t": {"rpy": (-7.0, 7.0), "p": (-1e4, 1e4), "v": (-30.0, 30.0), "omega": (-100.0, 100.0),
                     "q": (-7.0, 7.0), "dq": (-200.0, 200.0)},
    "contact_forces_t": {"force": (-3000.0, 3000.0)},
    "quadruped_observer_t": {"tau_1": (-1e4, 1e4), "tau_2": (-1e3, 1e3), "force_world": (-1e4, 1e4),
                             "omega_hat": (-100.0, 100.0), "v_hat": (-30.0, 30.0)},
    "quadrotor_state_t": {"p": (-1e4, 1e4), "v": (-100.0, 100.0), "omega": (-100.0, 100.0),
                          "accel": (-500.0, 500.0)},
    "quadrotor_observer_t": {"tau_1": (-1e3, 1e3), "tau_2": (-1e3, 1e3), "p_hat": (-1e4, 1e4),
                             "v_hat": (-100.0, 100.0)},
    "quadrotor_command_t": {"thrust_accel": (-1.0, 200.0), "body_rates": (-100.0, 100.0)},
    "predicted_trajectory_t": {"dt": (0.0, 10.0), "p": (-1e4, 1e4), "v": (-100.0, 100.0)},
    "quadruped_plan_t": {"dt": (0.0, 10.0), "x": (-1e4, 1e4), "u": (-1e4, 1e4), "foot_pos": (-1e4, 1e4),
                         "foot_vel": (-1e3, 1e3), "p_ref": (-1e4, 1e4)},
    "odometry_pose_t": {"p": (-1e4, 1e4), "position_std": (0.0, 1e3)},
    "point_cloud_t": {"origin": (-1e4, 1e4), "points": (-1e4, 1e4)},
    "obstacle_list_t": {"center": (-1e4, 1e4), "radius": (0.0, 1e3)},
    "mission_goal_t": {"payload_goal": (-1e4, 1e4), "speed": (0.0, 10.0), "formation_offset": (-100.0, 100.0),
                       "quadrotor_height": (-100.0, 100.0)},
}

UNIT_QUATERNIONS: dict[str, tuple[str, ...]] = {
    "low_state_t": ("imu_quat",), "base_state_t": ("quat",), "quadrotor_state_t": ("quat",),
    "odometry_pose_t": ("quat",),
}


def _flat(value: Any) -> list:
    """The elements of a (nested) array field as one list; a scalar as a list of one."""
    if not isinstance(value, (list, tuple)):
        return [value]
    if value and isinstance(value[0], (list, tuple)):
        return [x for v in value for x in _flat(v)]
    return value  # type: ignore[return-value]


def violation(msg: object, ignore: tuple[str, ...] = ()) -> str | None:
    """The first implausible field of ``msg`` as text, or None; fields in ``ignore`` are not
    judged (a value whose scale is not known yet)."""
    name = type(msg).__name__
    for field in UNIT_QUATERNIONS.get(name, ()):
        q = _flat(getattr(msg, field))
        norm = math.sqrt(sum(x * x for x in q))
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            return f"{field} has norm {norm:.6g}, not a rotation"
    for field, (lo, hi) in BOUNDS.get(name, {}).items():
        if field in ignore:
            continue
        values = _flat(getattr(msg, field))
        if values and lo <= min(values) and max(values) <= hi:
            continue
        for x in values:  # (min and max skip a NaN; this finds it, or the value out of bounds)
            if not lo <= x <= hi:
                return f"field {field} = {x:.6g} outside [{lo:g}, {hi:g}]"
    return None
