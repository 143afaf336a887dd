"""The one conversion between cabletow's frames and PX4's (MAVLink boundary only).

cabletow: world ENU (x east/transport direction, y north, z up), body FLU (forward, left, up).
PX4/MAVLink: world NED (x north, y east, z down), body FRD (forward, right, down).
Quaternions are (w, x, y, z) and rotate body vectors into the world frame.

Both frame changes are rotations by pi, hence their own inverses:
  ENU <-> NED: (x, y, z) -> (y, x, -z), the rotation by pi about (1, 1, 0)/sqrt(2);
  FLU <-> FRD: (x, y, z) -> (x, -y, -z), the rotation by pi about x.
So R_ned_frd = T_ne R_enu_flu T_fb and the same formula maps back.

Only the MAVLink side uses these: ``cabletow/sim/px4_emulator.py`` (the emulated PX4) and ``cabletow/quadrotor/px4_link.py``.
"""

from __future__ import annotations

import numpy as np

from cabletow.math.so3 import quat_multiply, quat_normalize

_S = 1.0 / np.sqrt(2.0)
Q_ENU_NED = np.array([0.0, _S, _S, 0.0])
"""Quaternion of the world frame change ENU <-> NED (pi about (1,1,0)/sqrt 2), (w,x,y,z)."""
Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])
"""Quaternion of the body frame change FLU <-> FRD (pi about x), (w,x,y,z)."""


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
