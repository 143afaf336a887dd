"""Desired quadrotor trajectory x^qd, u^qd (paper III-B2, (3)) by differential flatness.

From a position reference p(t) with derivatives v, a (and optionally jerk j) along the MPC
horizon and a yaw angle, the thrust acceleration, attitude and body rates follow from the ENU
form of (2b), dv/dt = -g e3 + a R e3 + tau_2 (R body->world; see ``observer.py`` for the
mapping to the paper's NED-like notation):

    f      = a_ref + g e3 - tau_2          (tau_2 = 0 unless the observer's estimate is used)
    a^qd   = |f|,   z_b = f / |f|
    R^qd   = [x_b, y_b, z_b],  y_b = z_b x x_c / |.|, x_b = y_b x z_b,  x_c = (cos yaw, sin yaw, 0)
    omega^qd: with h = (j - (z_b . j) z_b) / a^qd,  omega_x = -h . y_b,  omega_y = h . x_b,
              omega_z = (omega_x z_b.x_c + yaw_rate y_b.y_c) / (x_b.x_c)  (from y_b . x_c = 0);
              without jerk: omega_k = Log(R_k^T R_{k+1}) / dt.

``formation_reference`` builds the position reference of the soft formation (10a):
p^q_ref(t) = p(t) - p^d with p(.) the quadruped's predicted CoM trajectory (the paper's p^d is
the quadruped's position *minus* the quadrotor's), smoothed by a least-squares polynomial fit
over the horizon so that p, v, a, j are mutually consistent (flat outputs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabletow.math.so3 import Log
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.params import UNITLESS, param, parameters
from cabletow.types import PredictedTrajectory, QuadrotorState

_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class DesiredTrajectory:
    """x^qd, u^qd at the knots t0 + k dt, k = 0..N (world ENU, body FLU)."""

    t0: float
    """Time of knot 0 [s]."""
    dt: float
    """Knot spacing [s]."""
    p: np.ndarray
    """(N+1, 3) desired position p^qd [m]."""
    v: np.ndarray
    """(N+1, 3) desired velocity v^qd [m/s]."""
    a: np.ndarray
    """(N+1, 3) desired acceleration [m/s^2]."""
    thrust_accel: np.ndarray
    """(N+1,) desired thrust acceleration a^qd [m/s^2]."""
    R: np.ndarray
    """(N+1, 3, 3) desired attitude R^qd, body->world."""
    omega: np.ndarray
    """(N+1, 3) desired body rates omega^qd, FLU [rad/s]."""
    tau_2: np.ndarray
    """(3,) velocity-level disturbance [m/s^2] assumed when computing a^qd, R^qd."""

    @property
    def horizon(self) -> int:
        return int(self.p.shape[0] - 1)

    def is_finite(self) -> bool:
        for x in (self.p, self.v, self.a, self.thrust_accel, self.R, self.omega, self.tau_2):
            if not np.isfinite(x).all():
                return False
        return True


@parameters
class ReferenceParams:
    min_thrust_dir_m_s2: float = param(1.0, "m/s^2", (0.01, 9.0))
    """Below this |a + g e3 - tau_2| the thrust direction is undefined: z_b = e3 is used."""
    max_accel_m_s2: float = param(4.0, "m/s^2", (0.1, 50.0))
    """Per-axis clamp on reference accelerations from the formation fit."""
    max_jerk_m_s3: float = param(20.0, "m/s^3", (0.1, 1000.0))
    """Per-axis clamp on reference jerk."""
    fit_degree: int = param(3, UNITLESS, (0, 5))
    """Degree of the polynomial fitted to the formation positions over the horizon."""
    max_traj_age_s: float = param(0.5, "s", (0.0, 10.0))
    """A quadruped trajectory whose t0 is older than this is treated as missing (quadrotor_mpc
    replaces it by its traj_max_age_s + delay_compensation_s: the reference starts that much
    later)."""


def _attitude(z_b: np.ndarray, yaw: float) -> np.ndarray:
    x_c = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y_b = np.cross(z_b, x_c)
    n = np.linalg.norm(y_b)
    if n < 1e-6:  # thrust horizontal along the heading: use the lateral heading axis instead
        y_c = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        x_b = np.cross(y_c, z_b)
        x_b /= np.linalg.norm(x_b)
        y_b = np.cross(z_b, x_b)
    else:
        y_b /= n
        x_b = np.cross(y_b, z_b)
    return np.column_stack([x_b, y_b, z_b])


def _attitudes(f: np.ndarray, thrust: np.ndarray, yaw: np.ndarray, min_thrust: float) -> np.ndarray:
    """:func:`_attitude` of every knot at once: (n, 3, 3) from thrust vectors f (n, 3)."""
    n = f.shape[0]
    z_b = np.where((thrust >= min_thrust)[:, None], f / np.maximum(thrust, 1e-300)[:, None], _E3)
    cy, sy = np.cos(yaw), np.sin(yaw)
    x_c = np.column_stack([cy, sy, np.zeros(n)])
    y_b = np.cross(z_b, x_c)
    ny = np.linalg.norm(y_b, axis=1)
    ok = ny >= 1e-6
    y_b = y_b / np.where(ok, ny, 1.0)[:, None]
    x_b = np.cross(y_b, z_b)
    if not np.all(ok):  # thrust horizontal along the heading: use the lateral heading axis instead
        bad = ~ok
        y_c = np.column_stack([-sy, cy, np.zeros(n)])[bad]
        xb = np.cross(y_c, z_b[bad])
        xb /= np.linalg.norm(xb, axis=1, keepdims=True)
        x_b[bad] = xb
        y_b[bad] = np.cross(z_b[bad], xb)
    return np.stack([x_b, y_b, z_b], axis=2)


def flat_reference(
    t0: float,
    dt: float,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    jerk: np.ndarray | None = None,
    yaw_rad: float | np.ndarray = 0.0,
    yaw_rate_rad_s: float | np.ndarray = 0.0,
    tau_2: np.ndarray | None = None,
    params: ReferenceParams | None = None,
) -> DesiredTrajectory:
    """x^qd, u^qd from position/velocity/acceleration (N+1, 3) arrays [m, m/s, m/s^2].

    ``jerk`` (N+1, 3) [m/s^3] gives analytic body rates; without it they come from finite
    differences of R^qd along the horizon. ``yaw_rad`` scalar or (N+1,); ``tau_2`` (3,)
    [m/s^2] the velocity-level disturbance to compensate (None = 0, the paper's reference).
    """
    prm = params or ReferenceParams()
    p = np.asarray(p, dtype=float)
    n1 = p.shape[0]
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    tau = np.zeros(3) if tau_2 is None else np.asarray(tau_2, dtype=float).reshape(3)
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=float), (n1,))
    yaw_rate = np.broadcast_to(np.asarray(yaw_rate_rad_s, dtype=float), (n1,))
    f = a + GRAVITY_M_S2 * _E3 - tau  # (2b) solved for the thrust vector a R e3
    thrust = np.linalg.norm(f, axis=1)
    R = _attitudes(f, thrust, yaw, prm.min_thrust_dir_m_s2)
    omega = np.zeros((n1, 3))
    if jerk is not None:
        j = np.broadcast_to(np.asarray(jerk, dtype=float), (n1, 3))
        x_b, y_b, z_b = R[:, :, 0], R[:, :, 1], R[:, :, 2]
        zj = np.einsum("ij,ij->i", z_b, j)
        h = (j - zj[:, None] * z_b) / np.maximum(thrust, prm.min_thrust_dir_m_s2)[:, None]
        wx = -np.einsum("ij,ij->i", h, y_b)
        wy = np.einsum("ij,ij->i", h, x_b)
        # y_b . x_c = 0 for all t  =>  exact yaw-axis rate of this attitude construction
        cy, sy = np.cos(yaw), np.sin(yaw)
        den = x_b[:, 0] * cy + x_b[:, 1] * sy
        den = np.where(np.abs(den) > 1e-3, den, np.copysign(1e-3, den))
        zx = z_b[:, 0] * cy + z_b[:, 1] * sy            # z_b . x_c
        yy = -y_b[:, 0] * sy + y_b[:, 1] * cy           # y_b . y_c
        omega = np.column_stack([wx, wy, (wx * zx + yaw_rate * yy) / den])
    elif n1 > 1:
        for k in range(n1 - 1):
            omega[k] = Log(R[k].T @ R[k + 1]) / dt
        omega[-1] = omega[-2]
    return DesiredTrajectory(float(t0), float(dt), p.copy(), v.copy(), a.copy(), thrust, R, omega, tau)


def hover_reference(t0: float, dt: float, N: int, position: np.ndarray, yaw_rad: float = 0.0,
                    tau_2: np.ndarray | None = None, params: ReferenceParams | None = None) -> DesiredTrajectory:
    """Hold ``position`` [m] with zero velocity over N steps."""
    p = np.tile(np.asarray(position, dtype=float).reshape(1, 3), (N + 1, 1))
    z = np.zeros((N + 1, 3))
    return flat_reference(t0, dt, p, z, z, z, yaw_rad, 0.0, tau_2, params)


def goto_reference(t0: float, dt: float, N: int, start: np.ndarray, target: np.ndarray, t_start: float,
                   speed_m_s: float, yaw_rad: float = 0.0, tau_2: np.ndarray | None = None,
                   params: ReferenceParams | None = None) -> DesiredTrajectory:
    """Straight line from ``start`` (left at ``t_start`` [s]) to ``target`` [m] at ``speed_m_s``,
    then hold (takeoff and landing ramps)."""
    start = np.asarray(start, dtype=float)
    target = np.asarray(target, dtype=float)
    d = target - start
    dist = float(np.linalg.norm(d))
    u = d / dist if dist > 1e-9 else np.zeros(3)
    ts = t0 + dt * np.arange(N + 1)
    s = np.clip(speed_m_s * (ts - t_start), 0.0, dist)
    p = start + s[:, None] * u
    moving = (s > 0.0) & (s < dist)
    v = np.where(moving[:, None], speed_m_s * u, 0.0)
    z = np.zeros((N + 1, 3))
    return flat_reference(t0, dt, p, v, z, z, yaw_rad, 0.0, tau_2, params)


def _poly_fit(ts: np.ndarray, y: np.ndarray, degree: int) -> tuple[np.ndarray, ...]:
    """Least-squares polynomial in (t - ts[0]); returns value, 1st, 2nd, 3rd derivative at ts."""
    s = ts - ts[0]
    deg = min(degree, len(ts) - 1)
    scale = max(float(s[-1]), 1e-9)
    x = s / scale
    V = np.vander(x, deg + 1, increasing=True)
    c, *_ = np.linalg.lstsq(V, y, rcond=None)  # (deg+1, 3)
    out = []
    coeffs = c
    for order in range(4):
        if coeffs.shape[0] == 0:
            out.append(np.zeros_like(y))
            continue
        Vk = np.vander(x, coeffs.shape[0], increasing=True)
        out.append((Vk @ coeffs) / scale**order)
        coeffs = coeffs[1:] * np.arange(1, coeffs.shape[0])[:, None]
    return tuple(out)


def formation_reference(
    quadruped_traj: PredictedTrajectory | None,
    p_d: np.ndarray,
    t0: float,
    dt: float,
    N: int,
    current_state: QuadrotorState,
    yaw_rad: float = 0.0,
    tau_2: np.ndarray | None = None,
    fallback_position: np.ndarray | None = None,
    params: ReferenceParams | None = None,
) -> tuple[DesiredTrajectory, bool]:
    """Soft-formation reference p^q_ref(t) = p(t) - p^d over t0 + k dt, k = 0..N.

    ``quadruped_traj``: the quadruped's predicted CoM trajectory (world ENU); ``p_d`` (3,) [m]
    the paper's desired relative position (quadruped minus quadrotor). Positions are sampled
    with :meth:`PredictedTrajectory.at` and smoothed by a polynomial fit (degree
    ``params.fit_degree``); accelerations and jerk are clamped.

    Returns (reference, used_quadruped). If the trajectory is missing, stale (t0 older than
    ``max_traj_age_s``) or non-finite, the reference hovers at ``fallback_position`` (the shell
    passes the last formation point) or, if None, at the current position.
    """
    prm = params or ReferenceParams()
    p_d = np.asarray(p_d, dtype=float).reshape(3)
    ok = (
        quadruped_traj is not None
        and t0 - quadruped_traj.t0 <= prm.max_traj_age_s
        and np.all(np.isfinite(quadruped_traj.p_world))
        and np.all(np.isfinite(quadruped_traj.v_world))
        and quadruped_traj.p_world.shape[0] >= 1
    )
    if not ok:
        hold = current_state.p_world if fallback_position is None else fallback_position
        hold = np.asarray(hold, dtype=float)
        if not np.all(np.isfinite(hold)):
            hold = np.asarray(current_state.p_world, dtype=float)
        return hover_reference(t0, dt, N, hold, yaw_rad, tau_2, prm), False
    ts = t0 + dt * np.arange(N + 1)
    pts = sample_positions(quadruped_traj, ts) - p_d
    p, v, a, j = _poly_fit(ts, pts, prm.fit_degree)
    a = np.clip(a, -prm.max_accel_m_s2, prm.max_accel_m_s2)
    j = np.clip(j, -prm.max_jerk_m_s3, prm.max_jerk_m_s3)
    return flat_reference(t0, dt, p, v, a, j, yaw_rad, 0.0, tau_2, prm), True


def formation_target(quadruped_traj: PredictedTrajectory | None, p_d: np.ndarray, t0: float, dt: float,
                     N: int) -> np.ndarray | None:
    """Raw (unsmoothed) p(t0 + k dt) - p^d, (N+1, 3) [m], for the formation term of (10a)."""
    if quadruped_traj is None or not np.all(np.isfinite(quadruped_traj.p_world)):
        return None
    ts = t0 + dt * np.arange(N + 1)
    return sample_positions(quadruped_traj, ts) - np.asarray(p_d, dtype=float).reshape(3)


def input_bounds(model: QuadrotorModel) -> tuple[np.ndarray, np.ndarray]:
    """u^q_min, u^q_max of (10e), (10f): [a, wx, wy, wz] [m/s^2, rad/s]."""
    w = np.asarray(model.max_body_rate_rad_s, dtype=float)
    return (np.concatenate([[model.min_thrust_accel_m_s2], -w]),
            np.concatenate([[model.max_thrust_accel_m_s2], w]))


def sample_positions(traj: PredictedTrajectory, ts: np.ndarray) -> np.ndarray:
    """Vectorised :meth:`PredictedTrajectory.at` positions at times ``ts`` (n,) -> (n, 3) [m]."""
    P = np.asarray(traj.p_world, dtype=float)
    V = np.asarray(traj.v_world, dtype=float)
    n = P.shape[0]
    s = (np.asarray(ts, dtype=float) - traj.t0) / traj.dt
    s_in = np.minimum(np.maximum(s, 0.0), n - 1)  # np.clip, without its dispatch overhead
    i = np.minimum(np.floor(s_in).astype(int), max(n - 2, 0))
    a = (s_in - i)[:, None]
    if n == 1:
        out = np.repeat(P[:1], len(s), axis=0)
    else:
        out = (1 - a) * P[i] + a * P[i + 1]
    extra = np.maximum(s - (n - 1), 0.0)[:, None] * traj.dt
    return out + extra * V[-1]
