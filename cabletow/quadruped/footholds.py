"""Foothold selection (Raibert heuristic) and swing-foot trajectories for the A1.

Touch-down position of a swing (world, feet as foot-frame centres)::

    p_td = p_hip(t_td) + v_cmd * T_stance / 2 + k (v - v_cmd)        (Raibert heuristic)
    z_td = height(x_td, y_td) + foot radius

where ``p_hip(t_td)`` is the nominal foot position under the hip, carried along the commanded
CoM motion to the touch-down time, and the correction ``k (v - v_cmd)`` is clipped to
``max_correction_m``. The swing curve from lift-off ``p0`` to touch-down ``p1`` over swing
progress s in [0, 1] uses the smoothstep ``h(s) = 3 s^2 - 2 s^3`` horizontally and adds a bump
``apex * 16 s^2 (1 - s)^2`` vertically: zero velocity at both ends, apex height at s = 0.5.

Ground height is 0 unless a ``height_fn(x, y) -> z`` hook is given (terrain).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cabletow.math.so3 import yaw_rotation
from cabletow.models import a1
from cabletow.params import param, parameters
from cabletow.quadruped.gait import GaitScheduler

HeightFn = Callable[[float, float], float]


@parameters
class FootholdParams:
    """Raibert foothold and swing-curve parameters."""

    raibert_gain_s: float = param(0.03, "s", (0.0, 0.2))
    """Velocity-error feedback gain k of the Raibert heuristic."""
    max_correction_m: float = param(0.10, "m", (0.0, 0.2))
    """Clip on the norm of the feedback term k (v - v_cmd)."""
    swing_apex_m: float = param(0.08, "m", (0.02, 0.15))
    """Swing apex height above the straight line lift-off -> touch-down."""
    foot_radius_m: float = param(a1.FOOT_RADIUS_M, "m", (0.0, 0.1))
    """Foot sphere radius: the foot frame sits this far above the ground."""


def swing_curve(
    p0: np.ndarray, p1: np.ndarray, s: float, duration_s: float, apex_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and velocity [m/s] on the swing curve at progress s in [0, 1]."""
    s = float(np.clip(s, 0.0, 1.0))
    h = 3 * s * s - 2 * s**3
    dh = (6 * s - 6 * s * s) / duration_s
    bump = 16 * s * s * (1 - s) ** 2
    dbump = 32 * s * (1 - s) * (1 - 2 * s) / duration_s
    pos = p0 + (p1 - p0) * h
    vel = (p1 - p0) * dh
    pos[2] += apex_m * bump
    vel[2] += apex_m * dbump
    return pos, vel


class FootholdPlanner:
    """Per-knot desired foot positions/velocities for :class:`cabletow.types.QuadrupedPlan`.

    State (explicit): ``anchor_world`` (4, 3), the last stance position of each foot, i.e. the
    lift-off point of a swing in progress.
    """

    def __init__(
        self,
        params: FootholdParams,
        nominal_feet_body: np.ndarray,
        height_fn: HeightFn | None = None,
    ) -> None:
        """``nominal_feet_body``: (4, 3) foot positions relative to the CoM, body, at the
        standing posture [m] (only x, y are used)."""
        self.params = params
        self.nominal_xy = np.asarray(nominal_feet_body, dtype=float)[:, :2].copy()
        self.height_fn = height_fn
        self.anchor_world: np.ndarray | None = None

    def ground_height(self, x: float, y: float) -> float:
        """Terrain height at (x, y) [m] (0 without a hook)."""
        return 0.0 if self.height_fn is None else float(self.height_fn(x, y))

    def update(self, feet_world: np.ndarray, contact_now: np.ndarray) -> None:
        """Record measured foot positions (4, 3) of the legs in stance now."""
        feet_world = np.asarray(feet_world, dtype=float)
        if self.anchor_world is None:
            self.anchor_world = feet_world.copy()
        else:
            self.anchor_world[contact_now] = feet_world[contact_now]

    def touchdown(
        self,
        t_td: float,
        t0: float,
        com_now: np.ndarray,
        yaw_now: float,
        v_world: np.ndarray,
        v_cmd_world: np.ndarray,
        yaw_rate_cmd: float,
        leg: int,
        stance_s: float,
    ) -> np.ndarray:
        """Raibert foothold of ``leg`` touching down at t_td [s] (world, foot-frame centre)."""
        dt = t_td - t0
        yaw = yaw_now + yaw_rate_cmd * dt
        hip = com_now + v_cmd_world * dt
        hip[:2] += (yaw_rotation(yaw)[:2, :2] @ self.nominal_xy[leg])
        corr = self.params.raibert_gain_s * (v_world - v_cmd_world)
        corr[2] = 0.0
        n = np.linalg.norm(corr)
        if n > self.params.max_correction_m:
            corr *= self.params.max_correction_m / n
        p = hip + v_cmd_world * stance_s / 2.0 + corr
        p[2] = self.ground_height(p[0], p[1]) + self.params.foot_radius_m
        return p

    def plan(
        self,
        gait: GaitScheduler,
        t0: float,
        dt: float,
        n: int,
        com_now: np.ndarray,
        yaw_now: float,
        v_world: np.ndarray,
        v_cmd_world: np.ndarray,
        yaw_rate_cmd: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Desired foot positions and velocities (n+1, 4, 3) at the knots t0 + k dt, world.

        Call :meth:`update` first (the anchors are the stance feet / lift-off points).
        """
        if self.anchor_world is None:
            raise RuntimeError("FootholdPlanner.update() must be called before plan()")
        gp = gait.params
        pos = np.empty((n + 1, 4, 3))
        vel = np.zeros((n + 1, 4, 3))
        com_now = np.asarray(com_now, dtype=float)
        v_cmd_world = np.asarray(v_cmd_world, dtype=float)
        for leg in range(4):
            foot = self.anchor_world[leg].copy()
            lift, td = gait.swing_window(t0, leg)
            p_end = None
            for k in range(n + 1):
                tk = t0 + k * dt
                while tk >= td:  # this swing is over: stand on its foothold
                    if p_end is None:
                        p_end = self.touchdown(td, t0, com_now, yaw_now, v_world, v_cmd_world,
                                               yaw_rate_cmd, leg, gp.stance_s)
                    foot = p_end
                    lift, td = gait.swing_window(td + 1e-9, leg)
                    p_end = None
                if lift <= tk < td:
                    if p_end is None:
                        p_end = self.touchdown(td, t0, com_now, yaw_now, v_world, v_cmd_world,
                                               yaw_rate_cmd, leg, gp.stance_s)
                    pos[k, leg], vel[k, leg] = swing_curve(
                        foot, p_end, (tk - lift) / (td - lift), td - lift, self.params.swing_apex_m
                    )
                else:
                    pos[k, leg] = foot
        return pos, vel
