"""The quadruped MPC's command and the targets x^d, u^d of the cost (9a) it sets.

x^d holds the heading (commanded, else the current one turning at the yaw rate), the CoM on a
straight line at the commanded velocity at ``com_height_m`` above the ground under it, the body
velocities that go with it and the stand posture; u^d is gravity compensation (minus the
observed tau_2) split evenly over the stance feet of each knot, in the body frame, and zero joint
velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from cabletow.math.so3 import euler_zyx_to_rot
from cabletow.models import a1
from cabletow.quadruped.centroidal import NU, NX, P, Q, TH


@dataclass(frozen=True)
class MpcCommand:
    """High-level command for the quadruped MPC."""

    v_world_xy: tuple[float, float] = (0.0, 0.0)
    """Desired CoM velocity, world x-y [m/s]."""
    yaw_rate_rad_s: float = 0.0
    """Desired yaw rate [rad/s]."""
    yaw_target_rad: float | None = None
    """Desired heading [rad]; None = keep the current heading (plus yaw_rate)."""
    gait: str = "auto"
    """'auto' (trot while a motion is commanded), 'trot' or 'stand'."""
    p_ref_xy: tuple[float, float] | None = None
    """Reference CoM position at t, world x-y [m] (the mission's path point); None = the
    reference starts from the measured CoM (pure velocity command)."""


def reference_from_goal(
    p_com_world: np.ndarray,
    goal_xy: np.ndarray,
    speed_m_s: float,
    slow_radius_m: float = 0.5,
    stop_radius_m: float = 0.05,
    yaw_target_rad: float | None = None,
) -> MpcCommand:
    """A velocity command toward ``goal_xy`` [m] at ``speed_m_s`` [m/s], slowing linearly
    inside ``slow_radius_m`` and standing inside ``stop_radius_m``."""
    d = np.asarray(goal_xy, dtype=float)[:2] - np.asarray(p_com_world, dtype=float)[:2]
    dist = float(np.linalg.norm(d))
    if not math.isfinite(dist) or dist < stop_radius_m:
        return MpcCommand((0.0, 0.0), 0.0, yaw_target_rad, "auto")
    speed = speed_m_s * min(1.0, dist / max(slow_radius_m, 1e-9))
    v = d / dist * speed
    return MpcCommand((float(v[0]), float(v[1])), 0.0, yaw_target_rad, "auto")


class References(NamedTuple):
    """What one solve tracks: the targets of (9a) and the gait's plan for the feet."""

    xd: np.ndarray        # (N+1, NX) state targets x^d
    ud: np.ndarray        # (N, NU) input targets u^d (also the force pattern of (9f): 0 in swing)
    contact: np.ndarray   # (N, 4) bool, the stance set C of each knot
    foot_pos: np.ndarray  # (N+1, 4, 3) planned foot positions, world [m]
    foot_vel: np.ndarray  # (N+1, 4, 3) planned foot velocities, world [m/s]


def state_reference(x0: np.ndarray, command: MpcCommand, v_eff: np.ndarray, yaw_rate: float, n: int,
                    dt: float, com_height_m: float, ground_height: Callable[[float, float], float]) -> np.ndarray:
    """x^d (n+1, NX) from the measured state ``x0``, the effective world velocity ``v_eff``
    (3,) [m/s] and yaw rate [rad/s] of the gait, and the ground height [m] at an x-y."""
    tk = np.arange(n + 1) * dt
    yaw0 = x0[TH][2]
    if command.yaw_target_rad is not None and math.isfinite(command.yaw_target_rad):
        yaw_d = yaw0 + (math.remainder(command.yaw_target_rad - yaw0, 2 * math.pi)) + 0 * tk
    else:
        yaw_d = yaw0 + yaw_rate * tk
    xd = np.zeros((n + 1, NX))
    xd[:, 2] = yaw_d
    p_start = x0[P][:2]
    if command.p_ref_xy is not None and np.all(np.isfinite(command.p_ref_xy)):
        p_start = np.asarray(command.p_ref_xy, dtype=float)
    xd[:, 3:5] = p_start + tk[:, None] * v_eff[:2]
    ground = np.array([ground_height(px, py) for px, py in xd[:, 3:5]])
    xd[:, 5] = ground + com_height_m
    xd[:, 8] = yaw_rate
    cy, sy = np.cos(yaw_d), np.sin(yaw_d)
    xd[:, 9] = cy * v_eff[0] + sy * v_eff[1]
    xd[:, 10] = -sy * v_eff[0] + cy * v_eff[1]
    xd[:, Q] = a1.STAND_JOINT_POSITIONS_RAD
    return xd


def input_reference(xd: np.ndarray, contact: np.ndarray, tau_2: np.ndarray, mass_kg: float,
                    gravity_world: np.ndarray) -> np.ndarray:
    """u^d (N, NU): -m (R(theta^d_k)^T g + tau_2) split over the stance feet of knot k (body
    frame), zero on swing feet and joint velocities."""
    n = contact.shape[0]
    n_stance = np.maximum(contact.sum(axis=1), 1)
    grav_body = np.stack([euler_zyx_to_rot(th).T @ gravity_world for th in xd[:-1, TH]])
    f_tot = -mass_kg * (grav_body + tau_2)  # (N, 3)
    ud = np.zeros((n, NU))
    ud[:, :12] = (np.repeat(contact, 3, axis=1) * np.tile(f_tot, 4)) / np.repeat(n_stance, 12).reshape(n, 12)
    return ud
