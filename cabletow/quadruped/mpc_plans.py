"""The quadruped MPC's plan as others use it: its CoM trajectory and world-frame forces, and the
fallback plans the shell executes when a solve of problem (9) fails (the last plan shifted in
time, then standing still)."""

from __future__ import annotations

import numpy as np

from cabletow.math.so3 import euler_zyx_to_rot
from cabletow.models import a1
from cabletow.quadruped.centroidal import NU, NX, P, Q, TH, V, W, CentroidalModel
from cabletow.types import BaseState, PredictedTrajectory, QuadrupedPlan


def plan_force_world(plan: QuadrupedPlan, k: int) -> np.ndarray:
    """(4, 3) ground reaction forces of knot k in the world frame [N]: R(theta_k) f_i."""
    rot = euler_zyx_to_rot(plan.x[k, TH])
    return plan.u[k, :12].reshape(4, 3) @ rot.T


def predicted_com(plan: QuadrupedPlan) -> PredictedTrajectory:
    """The plan's CoM trajectory (world positions and velocities), as sent to the quadrotor."""
    v_world = np.stack([euler_zyx_to_rot(x[TH]) @ x[V] for x in plan.x])
    return PredictedTrajectory(t0=plan.t0, dt=plan.dt, p_world=plan.x[:, P].copy(), v_world=v_world)


def shifted_plan(plan: QuadrupedPlan, t: float) -> QuadrupedPlan:
    """The plan re-based to start at t [s]: knots shifted by round((t - t0)/dt), last knot
    repeated (with zero joint velocity and the last contact set)."""
    n = plan.horizon
    shift = int(np.clip(round((t - plan.t0) / plan.dt), 0, n))
    idx_x = np.minimum(np.arange(n + 1) + shift, n)
    idx_u = np.minimum(np.arange(n) + shift, n - 1)
    u = plan.u[idx_u].copy()
    u[np.arange(n) + shift > n - 1, 12:] = 0.0
    return QuadrupedPlan(
        t0=float(t),
        dt=plan.dt,
        x=plan.x[idx_x].copy(),
        u=u,
        contact=plan.contact[idx_u].copy(),
        foot_pos_world=plan.foot_pos_world[idx_x].copy(),
        foot_vel_world=np.where((np.arange(n + 1) + shift > n)[:, None, None], 0.0,
                                plan.foot_vel_world[idx_x]),
    )


_DEFAULT_MODEL: list[CentroidalModel] = []


def stand_plan(
    base: BaseState,
    t: float,
    model: CentroidalModel | None = None,
    horizon_n: int = 10,
    dt_s: float = 0.03,
    tau_2: np.ndarray | None = None,
) -> QuadrupedPlan:
    """Safe fallback: hold the measured pose with all four feet down, zero velocities,
    gravity compensation split evenly over the feet (body frame), zero joint velocities."""
    if model is None:
        if not _DEFAULT_MODEL:
            _DEFAULT_MODEL.append(CentroidalModel())
        model = _DEFAULT_MODEL[0]
    x0 = model.state_from_base(base)
    if not np.all(np.isfinite(x0)):
        x0 = np.zeros(NX)
        x0[P] = [0.0, 0.0, 0.28]
        x0[Q] = a1.STAND_JOINT_POSITIONS_RAD
    x0[W] = 0.0
    x0[V] = 0.0
    rot = euler_zyx_to_rot(x0[TH])
    tau = np.zeros(3) if tau_2 is None or not np.all(np.isfinite(tau_2)) else np.asarray(tau_2)
    f = -model.mass_kg * (rot.T @ model.gravity_world + tau) / 4.0
    u = np.zeros((horizon_n, NU))
    u[:, :12] = np.tile(f, 4)
    feet = model.foot_positions_world(x0)
    return QuadrupedPlan(
        t0=float(t),
        dt=dt_s,
        x=np.tile(x0, (horizon_n + 1, 1)),
        u=u,
        contact=np.ones((horizon_n, 4), dtype=bool),
        foot_pos_world=np.tile(feet, (horizon_n + 1, 1, 1)),
        foot_vel_world=np.zeros((horizon_n + 1, 4, 3)),
    )
