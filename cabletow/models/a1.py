"""The Unitree A1: URDF location, leg/joint ordering, motor limits and the tow cable's attachment.

One source for the quadruped's description: pinocchio (controllers) and MuJoCo (sim plant) both
load the URDF returned by :func:`urdf_path`, shipped by the ``example-robot-data`` package.

Orderings
---------
Messages and the low-level interface use **Unitree order**: legs FR, FL, RR, RL, and per leg
(hip, thigh, calf). Pinocchio sorts joints alphabetically (FL, FR, RL, RR); convert with
:data:`UNITREE_TO_PIN` / :data:`PIN_TO_UNITREE` only.
"""

from __future__ import annotations

import functools
import pathlib
import sys

import numpy as np

LEGS: tuple[str, ...] = ("FR", "FL", "RR", "RL")
"""Leg names in Unitree order (front-right, front-left, rear-right, rear-left)."""

JOINTS_PER_LEG: tuple[str, ...] = ("hip", "thigh", "calf")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}_joint" for leg in LEGS for j in JOINTS_PER_LEG)
"""The 12 actuated joints in Unitree order."""

FOOT_FRAMES: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEGS)
"""URDF frames of the four feet, Unitree order."""

TRUNK_LINK = "trunk"

MOTOR_TORQUE_LIMIT_NM = 33.5
"""A1 motor torque limit [N·m] (URDF ``effort``)."""
MOTOR_VELOCITY_LIMIT_RAD_S = 21.0
"""A1 motor velocity limit [rad/s] (URDF ``velocity``)."""

FOOT_RADIUS_M = 0.02
"""Collision radius of the A1's feet [m] (spheres at the foot frames)."""

STAND_JOINT_POSITIONS_RAD = np.tile([0.0, 0.8, -1.6], 4)
"""Nominal standing posture, Unitree order [rad] (hip, thigh, calf per leg)."""

TOW_SITE_TRUNK_M: tuple[float, float, float] = (-0.1335, 0.0, 0.057)
"""Where the tow cable is attached: the trunk's rear top edge, trunk frame [m] (the sim plant
builds its cable's end there; the tow mission's standoff starts from it)."""

# Pinocchio's joint order (alphabetical by leg) as indices into the Unitree order.
_PIN_LEGS = ("FL", "FR", "RL", "RR")
PIN_TO_UNITREE = np.array([LEGS.index(leg) * 3 + j for leg in _PIN_LEGS for j in range(3)])
"""``q_unitree = q_pin[UNITREE_TO_PIN]``... see the two helpers below instead of indexing by hand."""
UNITREE_TO_PIN = np.argsort(PIN_TO_UNITREE)


def unitree_to_pin(v_unitree: np.ndarray) -> np.ndarray:
    """Reorder a 12-vector (joints) from Unitree order to pinocchio order."""
    return np.asarray(v_unitree)[PIN_TO_UNITREE]


def pin_to_unitree(v_pin: np.ndarray) -> np.ndarray:
    """Reorder a 12-vector (joints) from pinocchio order to Unitree order."""
    return np.asarray(v_pin)[UNITREE_TO_PIN]


@functools.cache
def robots_dir() -> pathlib.Path:
    """Root of example-robot-data's ``robots/`` folder (installed as a cmeel package)."""
    candidates = [pathlib.Path(p) for p in sys.path if p] + [pathlib.Path(sys.prefix)]
    for base in candidates:
        d = base / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    raise FileNotFoundError(
        "example-robot-data is not installed: no cmeel.prefix/share/example-robot-data/robots "
        "on sys.path (pip install example-robot-data)"
    )


def urdf_path() -> pathlib.Path:
    """The A1 URDF shipped by example-robot-data."""
    return robots_dir() / "a1_description" / "urdf" / "a1.urdf"


@functools.cache
def pinocchio_model():
    """The A1 as a pinocchio free-flyer model from the URDF, built once per process and shared
    (callers make their own ``createData()``; nobody changes the model)."""
    import pinocchio as pin  # here, so that the constants above load without pinocchio
    return pin.buildModelFromUrdf(str(urdf_path()), pin.JointModelFreeFlyer())


@functools.cache
def joint_position_limits() -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint position limits, Unitree order [rad], from the URDF's ``<limit>``."""
    import xml.etree.ElementTree as ET
    joints = {j.get("name"): j.find("limit") for j in ET.parse(urdf_path()).getroot().iter("joint")}
    lower = np.array([float(joints[n].get("lower")) for n in JOINT_NAMES])
    upper = np.array([float(joints[n].get("upper")) for n in JOINT_NAMES])
    return lower, upper
