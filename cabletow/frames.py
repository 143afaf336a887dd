"""The one conversion between cabletow's frames and PX4's (MAVLink boundary only).

cabletow: world ENU (x east/transport direction, y north, z up), body FLU (forward, left, up).
PX4/MAVLink: world NED (x north, y east, z down), body FRD (forward, right, down).
Quaternions are (w, x, y, z) and rotate body vectors into the world frame.

Both frame changes are rotations by pi, hence their own inverses:
  ENU <-> NED: (x, y, z) -> (y, x, -z), the rotation by pi about (1, 1, 0)/sqrt(2);
  FLU <-> FRD: (x, y, z) -> (x, -y, -z), the rotation by pi about x.
So R_ned_frd = T_ne R_enu_flu T_fb and the same formula maps back.

Only the MAVLink side uses these: ``cabletow/sim/px4_emulator.py`` and ``cabletow/quadrotor/px4_link.py``.
"""

from __future__ import annotations

import numpy as np

_S = 1.0 / np.sqrt(2.0)
Q_ENU_NED = np.array([0.0, _S, _S, 0.0])
"""Quaternion of the world frame change ENU <-> NED (pi about (1,1,0)/sqrt 2), (w,x,y,z)."""
Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])
"""Quaternion of the body frame change FLU <-> FRD (pi about x), (w,x,y,z)."""


# --------------------------------------------------------------------------- quaternion helpers
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (the same rotation); identity if |q| is ~0 or non-finite."""
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = q / n
    return -q if q[0] < 0.0 else q


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit (w, x, y, z) quaternion (body -> world)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of R = Rz(yaw) Ry(pitch) Rx(roll) [rad], (w, x, y, z)."""
    cr, sr = np.cos(roll_rad / 2), np.sin(roll_rad / 2)
    cp, sp = np.cos(pitch_rad / 2), np.sin(pitch_rad / 2)
    cy, sy = np.cos(yaw_rad / 2), np.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_euler_zyx(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a unit quaternion, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = q
    roll = float(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    pitch = float(np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)))
    yaw = float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return roll, pitch, yaw


# --------------------------------------------------------------------------- vectors
def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """World vector (position [m], velocity [m/s], ...) ENU -> NED, (3,)."""
    v = np.asarray(v, dtype=float)
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """World vector NED -> ENU, (3,)."""
    return enu_to_ned(v)


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """Body vector (rates [rad/s], specific force [m/s^2], ...) FLU -> FRD, (3,)."""
    v = np.asarray(v, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Body vector FRD -> FLU, (3,)."""
    return flu_to_frd(v)


# --------------------------------------------------------------------------- attitude
def quat_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Attitude body(FLU)->world(ENU) -> body(FRD)->world(NED), unit (w, x, y, z), w >= 0."""
    q = quat_multiply(quat_multiply(Q_ENU_NED, np.asarray(q_enu_flu, dtype=float)), Q_FLU_FRD)
    return quat_normalize(q)


def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude body(FRD)->world(NED) -> body(FLU)->world(ENU), unit (w, x, y, z), w >= 0."""
    return quat_enu_flu_to_ned_frd(q_ned_frd)
