"""The numbers of one QP of problem (9) that come from the model: the centroidal dynamics (1)
linearised about the previous solution and Euler-discretised (9b), the foot velocity rows, the
force and joint bounds of (9e), (9f) and the half-spaces that linearise (9c), (9d).

Each row is affine in z = (x, u) about the linearisation point (xs, us): a row g(x, u) = target
is written G_x x + G_u u = target - (g(xs, us) - G_x xs - G_u us).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from cabletow.quadruped.centroidal import NU, NX, HorizonLinearisation
from cabletow.types import Obstacle, PredictedTrajectory

if TYPE_CHECKING:
    from cabletow.quadruped.mpc import QuadrupedMpcParams

INF = 1e30
"""OSQP's infinity: the bound of a one-sided or inactive row."""


def euler_dynamics(lin: HorizonLinearisation, xs: np.ndarray, us: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(9b) as x_{k+1} = Ad_k x_k + Bd_k u_k + c_k: Ad (N, NX, NX), Bd (N, NX, NU) and c (N, NX)
    of the Euler step x + dt f(x, u) linearised at the knots (xs[:N], us) [SI units, dt in s]."""
    n = us.shape[0]
    ad = np.eye(NX)[None] + dt * lin.a  # (9b) Euler
    bd = dt * lin.b
    c_dyn = (xs[:n] + dt * lin.f) - np.einsum("kab,kb->ka", ad, xs[:n]) - np.einsum("kab,kb->ka", bd, us)
    return ad, bd, c_dyn


def foot_velocity_rows(lin: HorizonLinearisation, xs: np.ndarray, us: np.ndarray, contact: np.ndarray,
                       foot_pos_ref: np.ndarray, foot_vel_ref: np.ndarray, gain_1_s: float,
                       max_feedback_m_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The foot velocity rows G_x x + G_u u = rhs, 12 per knot: a stance foot does not slide
    (world velocity 0, [24]); a swing foot follows the planned velocity plus the position
    feedback ``gain_1_s`` (p_planned - p_foot), clipped at ``max_feedback_m_s``. Returns G_x
    (N, 12, NX), G_u (N, 12, NU), rhs (N, 12)."""
    n = us.shape[0]
    gx = lin.gx.reshape(n, 12, NX)
    gu = lin.gu.reshape(n, 12, NU)
    c_foot = lin.foot_vel.reshape(n, 12) - np.einsum("kab,kb->ka", gx, xs[:n]) - np.einsum("kab,kb->ka", gu, us)
    swing = ~contact
    fb = gain_1_s * (foot_pos_ref[:n] - lin.foot_pos)
    fb_norm = np.linalg.norm(fb, axis=2, keepdims=True)
    fb *= np.minimum(1.0, max_feedback_m_s / np.maximum(fb_norm, 1e-9))
    target = foot_vel_ref[:n] + fb
    target = np.where(swing[:, :, None], target, 0.0).reshape(n, 12)
    return gx, gu, target - c_foot


def input_box(contact: np.ndarray, f_max_n: float, dq_lim: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (N, NU) on u: a stance foot's normal force in [0, ``f_max_n``] [N] (its tangential
    ones bounded by the pyramid rows (9e)), a swing foot's forces 0 (9f), joint velocities
    within +-``dq_lim`` (12,) [rad/s]."""
    n = contact.shape[0]
    ulo = np.empty((n, NU))
    uhi = np.empty((n, NU))
    st3 = np.repeat(contact, 3, axis=1).reshape(n, 4, 3)
    flo = np.where(st3, -INF, 0.0)
    fhi = np.where(st3, INF, 0.0)
    flo[:, :, 2] = 0.0
    fhi[:, :, 2] = np.where(contact, f_max_n, 0.0)
    ulo[:, :12], uhi[:, :12] = flo.reshape(n, 12), fhi.reshape(n, 12)
    ulo[:, 12:], uhi[:, 12:] = -dq_lim, dq_lim
    return ulo, uhi


def collision_half_spaces(
    prm: QuadrupedMpcParams,
    t: float,
    xs: np.ndarray,
    quadrotor_traj: PredictedTrajectory | None,
    obstacles: list[Obstacle] | tuple[Obstacle, ...],
) -> tuple[np.ndarray | None, np.ndarray]:
    """Normals (rows, 2) and lower bounds of the linearised (9c), (9d) half-spaces
    n . p_xy + s >= lower at knots 1..N, per knot the quadrotor then ``max_obstacles`` slots
    (the nearest obstacles first; empty slots and a quadrotor overhead: lower = -INF). n is
    the unit x-y direction away from the other body at the linearisation point ``xs``. The
    normals are None if a trajectory or obstacle is not finite."""
    n, n_obs, dt = prm.horizon_n, prm.max_obstacles, prm.dt_s
    normals = np.zeros((n, 1 + n_obs, 2))
    lower = np.full((n, 1 + n_obs), -INF)
    p_lin = xs[1:, 3:5]  # CoM x-y at knots 1..N

    def half_space(centres: np.ndarray, radius, col: int) -> None:
        d = p_lin - centres
        dist = np.linalg.norm(d, axis=1)
        nrm = np.where(dist[:, None] > 1e-6, d / np.maximum(dist, 1e-6)[:, None], [1.0, 0.0])
        normals[:, col] = nrm
        lower[:, col] = radius + np.sum(nrm * centres, axis=1)

    if quadrotor_traj is not None:
        pq3 = np.array([quadrotor_traj.at(t + k * dt)[0] for k in range(1, n + 1)])
        if not np.all(np.isfinite(pq3)):
            return None, lower.ravel()
        # (9c) is a distance between centres in 3-D; with the height gap dz of the
        # prediction it holds exactly when the x-y distance is at least
        # sqrt(r_1^2 - dz^2), and always once dz >= r_1 (the quadrotor overhead).
        dz = np.abs(pq3[:, 2] - xs[1:, 5])
        r_xy = np.sqrt(np.maximum(prm.separation_r1_m ** 2 - dz ** 2, 0.0))
        half_space(pq3[:, :2], r_xy, 0)
        lower[:, 0] = np.where(dz >= prm.separation_r1_m, -INF, lower[:, 0])
    obs = [o for o in obstacles]
    for o in obs:
        if not (np.all(np.isfinite(o.center_world)) and math.isfinite(o.radius_m)):
            return None, lower.ravel()
    obs.sort(key=lambda o: float(np.linalg.norm(np.asarray(o.center_world)[:2] - xs[0, 3:5])))
    for j, o in enumerate(obs[:n_obs]):
        c = np.tile(np.asarray(o.center_world, dtype=float)[:2], (n, 1))
        half_space(c, prm.obstacle_r2_m + o.radius_m, 1 + j)
    return normals.reshape(-1, 2), lower.ravel()
