"""Small, pure math helpers (SO(3))."""

from cabletow.math.so3 import (
    Exp,
    Exp_batch,
    Log,
    hat,
    project_to_so3,
    quat_to_rot,
    right_jacobian,
    rot_to_quat,
    vee,
    yaw_rotation,
)

__all__ = [
    "Exp",
    "Log",
    "hat",
    "vee",
    "right_jacobian",
    "quat_to_rot",
    "rot_to_quat",
    "project_to_so3",
    "yaw_rotation",
    "Exp_batch",
]
