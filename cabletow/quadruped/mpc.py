"""The quadruped's MPC, problem (9), solved by SQP in real-time-iteration style with OSQP.

Each call of :meth:`QuadrupedMpc.solve` does one SQP iteration (RTI): it linearises the
centroidal model with full kinematics (1) and the foot kinematics about the previous solution
shifted in time (first call: the measured state held), builds the QP in the full variables
``z = col{x_0..x_N, u_0..u_{N-1}, s}`` (``s``: slacks of the soft collision constraints) and
solves it warm-started. The QP's sparsity is fixed at construction; a solve only writes new
values (vectorised, through precomputed index arrays into the CSC data) and bounds.

QP (k = 0..N-1 unless noted)::

    min  sum_k |x_k - x^d_k|^2_Lx + |u_k - u^d_k|^2_Lu + |x_N - x^d_N|^2_LN + w1 s + w2 |s|^2  (9a)
    x_0 = x(t)                                                         measured state
    x_{k+1} = A_k x_k + B_k u_k + c_k      Euler step of (1), tau_1, tau_2 held       (9b)
    R(v + omega x r_i + dr_i/dq v^j) = 0          stance feet do not slide ([24])
                                     = v_sw + k_sw (p_sw - p_foot)   swing feet follow the swing curve
    +-f_x - mu f_z <= 0, +-f_y - mu f_z <= 0, 0 <= f_z <= f_max        stance legs (9e)
    f_j = 0                                                            swing legs  (9f)
    |v^j| <= dq_max;  q_min <= q_k <= q_max  (k = 1..N)                URDF / motor limits
    n_k . (p_k - p^q_k)_xy + s >= r_1                    (k = 1..N), soft (9c)
    n_ko . (p_k - p_o)_xy + s >= r_2 + radius_o          (k = 1..N), soft (9d)
    s >= 0

``n`` are the unit x-y directions away from the other robot / obstacle at the linearisation
point (the half-space linearisation of the distance constraints). Friction pyramids act on the
body-frame forces as (9e) is written. Every solve is checked (input finite, bounds ordered,
OSQP status solved, solution finite, primal residual of the QP small); a failed solve returns
``ok=False`` and no plan: the shell falls back on :func:`shifted_plan`, then :func:`stand_plan`
(see :meth:`QuadrupedMpc.fallback_plan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from cabletow.models import a1
from cabletow.quadruped.centroidal import (
    NU,
    NX,
    P,
    Q,
    TH,
    V,
    VJ,
    W,
    CentroidalModel,
    CentroidalParams,
    linearise_horizon,
    rot_zyx,
)
from cabletow.quadruped.footholds import FootholdParams, FootholdPlanner, HeightFn
from cabletow.quadruped.gait import GaitParams, GaitScheduler
from cabletow.types import BaseState, Obstacle, PredictedTrajectory, QuadrupedPlan

_INF = 1e30  # OSQP's infinity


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


@dataclass(frozen=True)
class QuadrupedMpcParams:
    """Parameters of the quadruped MPC (9). Weights are quadratic-cost diagonals."""

    horizon_n: int = field(default=10, metadata={"bounds": (5, 40)})
    """Number of knots N [-]."""
    dt_s: float = field(default=0.03, metadata={"bounds": (0.01, 0.05)})
    """Knot spacing [s]."""
    com_height_m: float = 0.28
    """Nominal CoM height above the ground [m], bounds (0.2, 0.34)."""
    friction_mu: float = 0.5
    """Friction coefficient mu_c of the pyramid (9e) [-], bounds (0.1, 1.2)."""
    f_max_n: float = 250.0
    """Upper bound on the normal force of a stance foot [N], bounds (50, 500)."""
    separation_r1_m: float = 0.7
    """Safe distance r_1 between the two robots' centres (9c) [m]."""
    obstacle_r2_m: float = 0.4
    """Safe x-y distance r_2 from the CoM to an obstacle's surface (9d) [m]."""
    max_obstacles: int = 4
    """Obstacle constraints allocated per knot (nearest ones used) [-]."""
    slack_linear_weight: float = 1e4
    """Linear penalty on the collision slacks [1/m]."""
    slack_quadratic_weight: float = 1e5
    """Quadratic penalty on the collision slacks [1/m^2]."""
    weight_theta: tuple[float, float, float] = (200.0, 200.0, 50.0)
    """Lx on (roll, pitch, yaw) [1/rad^2]."""
    weight_p: tuple[float, float, float] = (100.0, 100.0, 300.0)
    """Lx on CoM position [1/m^2]."""
    weight_omega: tuple[float, float, float] = (2.0, 2.0, 2.0)
    """Lx on base angular velocity [s^2/rad^2]."""
    weight_v: tuple[float, float, float] = (10.0, 10.0, 10.0)
    """Lx on CoM velocity [s^2/m^2]."""
    weight_q: float = 1.0
    """Lx on joint positions (toward the stand posture) [1/rad^2]."""
    weight_force: float = 1e-4
    """Lu on ground reaction forces (toward gravity compensation) [1/N^2]."""
    weight_joint_velocity: float = 1e-3
    """Lu on joint velocities [s^2/rad^2]."""
    terminal_weight_scale: float = 5.0
    """L_N = scale * Lx [-]."""
    swing_feedback_gain_1_s: float = 15.0
    """Position feedback of the swing-foot velocity constraint [1/s]."""
    swing_feedback_max_m_s: float = 0.5
    """Clip on the swing-foot position feedback velocity [m/s]."""
    joint_limit_margin_rad: float = 0.05
    """Margin inside the URDF joint limits [rad]."""
    joint_velocity_limit_rad_s: float = a1.MOTOR_VELOCITY_LIMIT_RAD_S
    """Joint velocity bound (also clipped to the URDF's) [rad/s]."""
    gait_speed_threshold_m_s: float = 0.02
    """'auto' gait: trot while |v_cmd| or |yaw_rate| exceeds this [m/s or rad/s]."""
    max_speed_m_s: float = 0.6
    """Clip on the commanded speed [m/s]."""
    osqp_max_iter: int = 4000
    """OSQP iteration limit [-]."""
    osqp_eps_abs: float = 1e-4
    """OSQP absolute tolerance [-]."""
    osqp_eps_rel: float = 1e-4
    """OSQP relative tolerance [-]."""
    force_scale_n: float = 30.0
    """OSQP sees forces in units of this (and friction/force-box rows divided by it) [N]."""
    osqp_check_termination: int = 5
    """OSQP checks convergence every this many iterations [-]."""
    residual_tol: float = 1e-2
    """Accepted max constraint violation of the QP solution [SI units of the row; force rows
    in units of force_scale_n]."""
    max_shift_failures: int = 5
    """Consecutive failures served by the shifted previous plan before standing [-]."""
    gait: GaitParams = field(default_factory=GaitParams)
    footholds: FootholdParams = field(default_factory=FootholdParams)
    model: CentroidalParams = field(default_factory=CentroidalParams)


@dataclass(frozen=True)
class MpcResult:
    """Outcome of one SQP iteration of (9)."""

    ok: bool
    status: str
    plan: QuadrupedPlan | None
    """The solution (None when not ok: use :meth:`QuadrupedMpc.fallback_plan`)."""
    predicted_com: PredictedTrajectory | None
    """CoM trajectory of the plan, for the quadrotor's MPC (10a), (10c)."""
    iterations: int
    """OSQP iterations [-]."""
    residual: float
    """Max constraint violation of the QP solution [row units]; inf if unsolved."""
    cost: float
    """QP objective (9a) at the solution (constant terms included) [-]; nan if unsolved."""
    max_slack_m: float = 0.0
    """Largest collision slack [m] (0 = (9c), (9d) hold as linearised)."""


@dataclass(frozen=True)
class QpData:
    """The QP of one iteration: min 0.5 z'Pz + q'z + c s.t. l <= Az <= u (for the bench)."""

    p: sp.csc_matrix
    q: np.ndarray
    a: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    const: float


def plan_force_world(plan: QuadrupedPlan, k: int) -> np.ndarray:
    """(4, 3) ground reaction forces of knot k in the world frame [N]: R(theta_k) f_i."""
    rot = rot_zyx(plan.x[k, TH])
    return plan.u[k, :12].reshape(4, 3) @ rot.T


def predicted_com(plan: QuadrupedPlan) -> PredictedTrajectory:
    """The plan's CoM trajectory (world positions and velocities), as sent to the quadrotor."""
    v_world = np.stack([rot_zyx(x[TH]) @ x[V] for x in plan.x])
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
    rot = rot_zyx(x0[TH])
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


def _base_finite(base: BaseState) -> bool:
    arrays = (base.quat_wxyz, base.p_world, base.v_world, base.omega_body, base.q, base.dq)
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays) and (
        np.linalg.norm(base.quat_wxyz) > 1e-6
    )


class QuadrupedMpc:
    """Problem (9) by real-time-iteration SQP on OSQP. State: the previous solution (warm
    start and linearisation point), the gait scheduler, the foothold planner, the solver."""

    def __init__(
        self, params: QuadrupedMpcParams = QuadrupedMpcParams(), height_fn: HeightFn | None = None
    ) -> None:
        self.params = params
        self.model = CentroidalModel(params.model)
        self.gait = GaitScheduler(params.gait)
        kin0 = self.model.kinematics(a1.STAND_JOINT_POSITIONS_RAD)
        self.footholds = FootholdPlanner(params.footholds, kin0.r, height_fn)
        self.height_fn = height_fn
        self.prev_z: np.ndarray | None = None
        self.prev_t0: float | None = None
        self.last_plan: QuadrupedPlan | None = None
        self.consecutive_failures = 0
        self.last_qp: QpData | None = None
        self.last_osqp_time_s = 0.0
        """OSQP's own update + solve time of the last iteration [s] (diagnostics)."""
        self._build_structure()

    # ------------------------------------------------------------------ structure
    def _build_structure(self) -> None:
        prm = self.params
        n = prm.horizon_n
        n_obs = prm.max_obstacles
        self.nxv = (n + 1) * NX
        self.nuv = n * NU
        self.ns = n * (1 + n_obs)
        self.nz = self.nxv + self.nuv + self.ns
        ix = lambda k: k * NX  # noqa: E731
        iu = lambda k: self.nxv + k * NU  # noqa: E731
        ks = np.arange(n)
        rows, cols, kinds = [], [], []
        row = 0

        def add(r: np.ndarray, c: np.ndarray) -> None:
            r, c = np.broadcast_arrays(np.asarray(r), np.asarray(c))
            rows.append(r.ravel())
            cols.append(c.ravel())

        # A. x_0 = x(t)
        add(np.arange(NX), np.arange(NX))
        self._row_init = slice(0, NX)
        row = NX
        # B. dynamics (9b): x_{k+1} - Ad x_k - Bd u_k = c_k
        mask_a = np.eye(NX, dtype=bool)
        for rs, cs in ((TH, TH), (TH, W), (P, TH), (P, V), (W, W), (W, Q), (V, TH), (V, W), (V, V)):
            mask_a[rs, cs] = True
        mask_b = np.zeros((NX, NU), dtype=bool)
        mask_b[W, :12] = True
        mask_b[V, :12] = True
        mask_b[Q, VJ] = np.eye(12, dtype=bool)
        self._ar, self._ac = np.nonzero(mask_a)
        self._br, self._bc = np.nonzero(mask_b)
        r0 = row + ks[:, None] * NX
        add(r0 + np.arange(NX), (ks[:, None] + 1) * NX + np.arange(NX))  # +I on x_{k+1}
        self._slot_dyn_a = sum(len(r) for r in rows)
        add(r0 + self._ar, ks[:, None] * NX + self._ac)
        self._slot_dyn_b = sum(len(r) for r in rows)
        add(r0 + self._br, self.nxv + ks[:, None] * NU + self._bc)
        self._row_dyn = slice(row, row + n * NX)
        row += n * NX
        # C. foot velocities (no slip / swing tracking), 12 rows per knot
        mask_gx = np.ones((12, NX), dtype=bool)
        mask_gx[:, P] = False
        mask_gu = np.zeros((12, NU), dtype=bool)
        mask_gu[:, VJ] = True
        self._gxr, self._gxc = np.nonzero(mask_gx)
        self._gur, self._guc = np.nonzero(mask_gu)
        r0 = row + ks[:, None] * 12
        self._slot_gx = sum(len(r) for r in rows)
        add(r0 + self._gxr, ks[:, None] * NX + self._gxc)
        self._slot_gu = sum(len(r) for r in rows)
        add(r0 + self._gur, self.nxv + ks[:, None] * NU + self._guc)
        self._row_foot = slice(row, row + n * 12)
        row += n * 12
        # D. friction pyramids (9e), 16 rows per knot (constant values)
        fr, fc, fv = [], [], []
        mu = prm.friction_mu
        for leg in range(4):
            for face, (axis, sgn) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
                fr += [4 * leg + face] * 2
                fc += [3 * leg + axis, 3 * leg + 2]
                fv += [sgn, -mu]
        fr, fc, fv = np.array(fr), np.array(fc), np.array(fv)
        self._slot_fric = sum(len(r) for r in rows)
        add(row + ks[:, None] * 16 + fr, self.nxv + ks[:, None] * NU + fc)
        self._fric_vals = np.tile(fv, n)
        self._row_fric = slice(row, row + n * 16)
        row += n * 16
        # E. input box: forces (9f / f_z range) and joint velocities
        self._slot_ubox = sum(len(r) for r in rows)
        add(row + np.arange(self.nuv), self.nxv + np.arange(self.nuv))
        self._row_ubox = slice(row, row + self.nuv)
        row += self.nuv
        # F. joint position box, knots 1..N
        qcols = (ks[:, None] + 1) * NX + 12 + np.arange(12)
        add(row + np.arange(n * 12), qcols.ravel())
        self._row_qbox = slice(row, row + n * 12)
        row += n * 12
        # G, H. separation (9c) and obstacles (9d), knots 1..N, one slack per row
        n_coll = n * (1 + n_obs)
        kk = np.repeat(ks + 1, 1 + n_obs)
        self._slot_coll = sum(len(r) for r in rows)
        add(row + np.arange(n_coll)[:, None], np.stack(
            [kk * NX + 3, kk * NX + 4, self.nxv + self.nuv + np.arange(n_coll)], axis=1))
        self._row_coll = slice(row, row + n_coll)
        self._coll_knot = kk  # knot of each collision row (1..N)
        row += n_coll
        # I. slacks >= 0
        add(row + np.arange(self.ns), self.nxv + self.nuv + np.arange(self.ns))
        self._row_slack = slice(row, row + self.ns)
        row += self.ns
        self.m = row

        rows_a = np.concatenate(rows)
        cols_a = np.concatenate(cols)
        self.nnz = rows_a.size
        pattern = sp.coo_matrix(
            (np.arange(1, self.nnz + 1, dtype=float), (rows_a, cols_a)), shape=(self.m, self.nz)
        ).tocsc()
        if pattern.nnz != self.nnz:
            raise AssertionError("duplicate entries in the QP pattern")
        self._perm = (pattern.data - 1).astype(np.int64)
        self._a_indices, self._a_indptr = pattern.indices.copy(), pattern.indptr.copy()
        self._vals = np.ones(self.nnz)  # constant entries stay 1 unless written below
        self._vals[self._slot_fric:self._slot_fric + self._fric_vals.size] = self._fric_vals

        # cost (9a): constant diagonal P
        lx = np.concatenate([prm.weight_theta, prm.weight_p, prm.weight_omega, prm.weight_v,
                             np.full(12, prm.weight_q)]).astype(float)
        lu = np.concatenate([np.full(12, prm.weight_force),
                             np.full(12, prm.weight_joint_velocity)])
        self._lx, self._lu = lx, lu
        wx = np.tile(lx, (n + 1, 1))
        wx[-1] *= prm.terminal_weight_scale
        self._wdiag = np.concatenate([wx.ravel(), np.tile(lu, n), np.full(self.ns, prm.slack_quadratic_weight)])
        self._p = sp.diags(2.0 * self._wdiag, format="csc")
        # scaling seen by OSQP: z = D z~, rows R A D; forces in units of force_scale_n
        col = np.ones(self.nz)
        force_cols = self.nxv + (np.arange(n)[:, None] * NU + np.arange(12)).ravel()
        col[force_cols] = prm.force_scale_n
        rsc = np.ones(self.m)
        rsc[self._row_fric] = 1.0 / prm.force_scale_n
        ubox_force = self._row_ubox.start + (np.arange(n)[:, None] * NU + np.arange(12)).ravel()
        rsc[ubox_force] = 1.0 / prm.force_scale_n
        self._col_scale, self._row_scale = col, rsc
        self._slot_scale = rsc[rows_a] * col[cols_a]
        self._solver = osqp.OSQP()
        a_pat = sp.csc_matrix((np.ones(self.nnz), self._a_indices, self._a_indptr), shape=(self.m, self.nz))
        self._solver.setup(
            sp.diags(2.0 * self._wdiag * col * col, format="csc"), np.zeros(self.nz), a_pat, -np.ones(self.m), np.ones(self.m),
            verbose=False, warm_starting=True, polishing=False, adaptive_rho=True,
            max_iter=prm.osqp_max_iter, eps_abs=prm.osqp_eps_abs, eps_rel=prm.osqp_eps_rel,
            eps_prim_inf=1e-5, eps_dual_inf=1e-5, check_termination=prm.osqp_check_termination,
        )
        self._dq_lim = np.minimum(self.model.dq_limit, prm.joint_velocity_limit_rad_s)

    @property
    def n_constraints(self) -> int:
        return self.m

    # ------------------------------------------------------------------ helpers
    def _fail(self, status: str, iterations: int = 0, residual: float = math.inf) -> MpcResult:
        self.consecutive_failures += 1
        self.prev_z = None  # re-linearise from scratch next time
        return MpcResult(False, status, None, None, iterations, residual, math.nan)

    def fallback_plan(self, t: float, base: BaseState) -> QuadrupedPlan:
        """What the shell executes after a failed solve: the last good plan shifted to t while
        failures are few and it still covers t, then the stand plan."""
        if self.can_shift(t):
            return shifted_plan(self.last_plan, t)
        return stand_plan(base, t, self.model, self.params.horizon_n, self.params.dt_s)

    def can_shift(self, t: float) -> bool:
        """Whether :meth:`fallback_plan` at ``t`` [s] gives the shifted last plan (else a stand)."""
        last = self.last_plan
        return (last is not None and self.consecutive_failures <= self.params.max_shift_failures
                and t < last.t0 + last.horizon * last.dt)

    def _warm_trajectory(self, t: float, x0: np.ndarray, u_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearisation point: previous solution shifted to t (interpolated), x_0 measured."""
        n = self.params.horizon_n
        if self.prev_z is None or self.prev_t0 is None:
            xs = np.tile(x0, (n + 1, 1))
            return xs, u_ref.copy()
        shift = (t - self.prev_t0) / self.params.dt_s
        if not (0.0 <= shift < n):
            xs = np.tile(x0, (n + 1, 1))
            return xs, u_ref.copy()
        px = self.prev_z[: self.nxv].reshape(n + 1, NX)
        pu = self.prev_z[self.nxv: self.nxv + self.nuv].reshape(n, NU)
        sx = np.clip(shift + np.arange(n + 1), 0, n)
        i0 = np.floor(sx).astype(int)
        i1 = np.minimum(i0 + 1, n)
        a = (sx - i0)[:, None]
        xs = (1 - a) * px[i0] + a * px[i1]
        su = np.clip(shift + np.arange(n), 0, n - 1)
        j0 = np.floor(su).astype(int)
        j1 = np.minimum(j0 + 1, n - 1)
        b = (su - j0)[:, None]
        us = (1 - b) * pu[j0] + b * pu[j1]
        xs[0] = x0
        # contact set may differ from the previous plan's: start swing forces at zero
        us[:, :12] = np.where(u_ref[:, :12] == 0.0, 0.0, us[:, :12])
        return xs, us

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        t: float,
        base: BaseState,
        tau_1: np.ndarray,
        tau_2: np.ndarray,
        command: MpcCommand = MpcCommand(),
        quadrotor_traj: PredictedTrajectory | None = None,
        obstacles: list[Obstacle] | tuple[Obstacle, ...] = (),
    ) -> MpcResult:
        """One SQP iteration of (9) at time t [s].

        base: estimated base state; tau_1 [rad/s^2], tau_2 [m/s^2]: observed uncertainties of
        (1c), (1d) (body frame), held over the horizon; command: velocity/heading command (see
        :func:`reference_from_goal`); quadrotor_traj: the quadrotor's latest prediction (9c);
        obstacles: local obstacles (9d).
        """
        prm = self.params
        n, dt = prm.horizon_n, prm.dt_s
        tau_1 = np.asarray(tau_1, dtype=float).reshape(3)
        tau_2 = np.asarray(tau_2, dtype=float).reshape(3)
        if not (math.isfinite(t) and _base_finite(base) and np.all(np.isfinite(tau_1))
                and np.all(np.isfinite(tau_2))):
            return self._fail("invalid_input")
        cmd_v = np.array(command.v_world_xy, dtype=float)
        if not (np.all(np.isfinite(cmd_v)) and math.isfinite(command.yaw_rate_rad_s)):
            return self._fail("invalid_command")
        x0 = self.model.state_from_base(base)
        if not np.all(np.isfinite(x0)):
            return self._fail("invalid_input")

        # ---- gait and references
        speed = float(np.linalg.norm(cmd_v))
        if speed > prm.max_speed_m_s:
            cmd_v *= prm.max_speed_m_s / speed
        moving = speed > prm.gait_speed_threshold_m_s or abs(command.yaw_rate_rad_s) > prm.gait_speed_threshold_m_s
        if command.gait == "trot" or (command.gait == "auto" and moving):
            self.gait.start(t)
        else:
            self.gait.stop(t)
        walk = self.gait.walk_factor(t) if command.gait != "stand" else 0.0
        v_eff = np.array([cmd_v[0], cmd_v[1], 0.0]) * walk
        yaw_rate = command.yaw_rate_rad_s * walk
        contact = self.gait.contact_schedule(t, dt, n)  # (N, 4) the set C per knot
        tk = np.arange(n + 1) * dt

        kin0 = self.model.kinematics(x0[Q])
        feet_now = self.model.foot_positions_world(x0, kin0)
        self.footholds.update(feet_now, self.gait.contact(t))
        foot_ref_pos, foot_ref_vel = self.footholds.plan(
            self.gait, t, dt, n, x0[P], x0[TH][2], rot_zyx(x0[TH]) @ x0[V], v_eff, yaw_rate)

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
        ground = np.array([self.footholds.ground_height(px, py) for px, py in xd[:, 3:5]])
        xd[:, 5] = ground + prm.com_height_m
        xd[:, 8] = yaw_rate
        cy, sy = np.cos(yaw_d), np.sin(yaw_d)
        xd[:, 9] = cy * v_eff[0] + sy * v_eff[1]
        xd[:, 10] = -sy * v_eff[0] + cy * v_eff[1]
        xd[:, Q] = a1.STAND_JOINT_POSITIONS_RAD

        n_stance = np.maximum(contact.sum(axis=1), 1)
        # u^d: gravity compensation (minus the observed tau_2) split over stance feet, body
        grav_body = np.stack([rot_zyx(th).T @ self.model.gravity_world for th in xd[:-1, TH]])
        f_tot = -self.model.mass_kg * (grav_body + tau_2)  # (N, 3)
        ud = np.zeros((n, NU))
        ud[:, :12] = (np.repeat(contact, 3, axis=1) * np.tile(f_tot, 4)) / np.repeat(n_stance, 12).reshape(n, 12)

        # ---- linearisation point and linearisation
        xs, us = self._warm_trajectory(t, x0, ud)
        kins = [kin0] + [self.model.kinematics(xs[k, Q]) for k in range(1, n)]
        lin = linearise_horizon(self.model, xs[:n], us, tau_1, tau_2, kins)
        if not (np.all(np.isfinite(lin.a)) and np.all(np.isfinite(lin.f)) and np.all(np.isfinite(lin.gx))):
            return self._fail("linearisation_not_finite")

        vals = self._vals
        ad = np.eye(NX)[None] + dt * lin.a  # (9b) Euler
        bd = dt * lin.b
        na, nb = self._ar.size, self._br.size
        vals[self._slot_dyn_a:self._slot_dyn_a + n * na] = -ad[:, self._ar, self._ac].ravel()
        vals[self._slot_dyn_b:self._slot_dyn_b + n * nb] = -bd[:, self._br, self._bc].ravel()
        c_dyn = (xs[:n] + dt * lin.f) - np.einsum("kab,kb->ka", ad, xs[:n]) - np.einsum("kab,kb->ka", bd, us)
        gx = lin.gx.reshape(n, 12, NX)
        gu = lin.gu.reshape(n, 12, NU)
        vals[self._slot_gx:self._slot_gx + n * self._gxr.size] = gx[:, self._gxr, self._gxc].ravel()
        vals[self._slot_gu:self._slot_gu + n * self._gur.size] = gu[:, self._gur, self._guc].ravel()
        c_foot = lin.foot_vel.reshape(n, 12) - np.einsum("kab,kb->ka", gx, xs[:n]) - np.einsum("kab,kb->ka", gu, us)
        swing = ~contact
        fb = prm.swing_feedback_gain_1_s * (foot_ref_pos[:n] - lin.foot_pos)
        fb_norm = np.linalg.norm(fb, axis=2, keepdims=True)
        fb *= np.minimum(1.0, prm.swing_feedback_max_m_s / np.maximum(fb_norm, 1e-9))
        target = foot_ref_vel[:n] + fb
        target = np.where(swing[:, :, None], target, 0.0).reshape(n, 12)

        lo = np.empty(self.m)
        hi = np.empty(self.m)
        lo[self._row_init] = hi[self._row_init] = x0
        lo[self._row_dyn] = hi[self._row_dyn] = c_dyn.ravel()
        lo[self._row_foot] = hi[self._row_foot] = (target - c_foot).ravel()
        lo[self._row_fric] = -_INF
        hi[self._row_fric] = 0.0
        # input box
        ulo = np.empty((n, NU))
        uhi = np.empty((n, NU))
        st3 = np.repeat(contact, 3, axis=1).reshape(n, 4, 3)
        flo = np.where(st3, -_INF, 0.0)
        fhi = np.where(st3, _INF, 0.0)
        flo[:, :, 2] = 0.0
        fhi[:, :, 2] = np.where(contact, prm.f_max_n, 0.0)
        ulo[:, :12], uhi[:, :12] = flo.reshape(n, 12), fhi.reshape(n, 12)
        ulo[:, 12:], uhi[:, 12:] = -self._dq_lim, self._dq_lim
        lo[self._row_ubox], hi[self._row_ubox] = ulo.ravel(), uhi.ravel()
        qlo = np.minimum(self.model.q_lower + prm.joint_limit_margin_rad, x0[Q])
        qhi = np.maximum(self.model.q_upper - prm.joint_limit_margin_rad, x0[Q])
        lo[self._row_qbox] = np.tile(qlo, n)
        hi[self._row_qbox] = np.tile(qhi, n)
        # collision rows (9c), (9d)
        coll_n, coll_lo = self._collision_rows(t, xs, quadrotor_traj, obstacles)
        if coll_n is None:
            return self._fail("invalid_collision_input")
        vals[self._slot_coll:self._slot_coll + 3 * coll_lo.size] = np.column_stack(
            [coll_n, np.ones(coll_lo.size)]).ravel()
        lo[self._row_coll] = coll_lo
        hi[self._row_coll] = _INF
        lo[self._row_slack] = 0.0
        hi[self._row_slack] = _INF

        # cost q
        wx = self._wdiag[: self.nxv].reshape(n + 1, NX)
        qv = np.empty(self.nz)
        qv[: self.nxv] = (-2.0 * wx * xd).ravel()
        qv[self.nxv: self.nxv + self.nuv] = (-2.0 * self._lu * ud).ravel()
        qv[self.nxv + self.nuv:] = prm.slack_linear_weight
        const = float(np.sum(wx * xd * xd) + np.sum(self._lu * ud * ud))

        # ---- validate, update, solve
        ax = vals[self._perm]
        if not (np.all(np.isfinite(ax)) and np.all(np.isfinite(qv)) and not np.any(np.isnan(lo))
                and not np.any(np.isnan(hi)) and np.all(lo <= hi)):
            return self._fail("invalid_qp_data")
        lo = np.clip(lo, -_INF, _INF)
        hi = np.clip(hi, -_INF, _INF)
        self.last_qp = QpData(self._p, qv, sp.csc_matrix((ax.copy(), self._a_indices, self._a_indptr),
                                                          shape=(self.m, self.nz)), lo.copy(), hi.copy(), const)
        rs, cs = self._row_scale, self._col_scale
        self._solver.update(q=qv * cs, l=np.clip(lo * rs, -_INF, _INF), u=np.clip(hi * rs, -_INF, _INF),
                            Ax=(vals * self._slot_scale)[self._perm])
        if self.prev_z is not None:
            zw = np.concatenate([xs.ravel(), us.ravel(), np.zeros(self.ns)])
            self._solver.warm_start(x=zw / cs)
        res = self._solver.solve(raise_error=False)
        self.last_osqp_time_s = float(res.info.solve_time + res.info.update_time)
        status = str(res.info.status)
        iters = int(res.info.iter)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            return self._fail(status, iters)
        if res.x is None or not np.all(np.isfinite(res.x)):
            return self._fail("solution_not_finite", iters)
        z = res.x * cs
        az = self.last_qp.a @ z
        # violation per row, force rows (friction, force box) in units of force_scale_n
        residual = float(max(np.max((lo - az) * rs), np.max((az - hi) * rs), 0.0))
        if residual > prm.residual_tol:
            return self._fail("residual_too_large", iters, residual)
        z[self.nxv + self.nuv:] = np.maximum(z[self.nxv + self.nuv:], 0.0)  # slacks >= 0 up to eps
        cost = float(0.5 * z @ (self._p @ z) + qv @ z + const)

        # ---- accept
        self.prev_z = z.copy()
        self.prev_t0 = float(t)
        self.consecutive_failures = 0
        xsol = z[: self.nxv].reshape(n + 1, NX).copy()
        usol = z[self.nxv: self.nxv + self.nuv].reshape(n, NU).copy()
        usol[:, :12] = np.where(np.repeat(contact, 3, axis=1), usol[:, :12], 0.0)  # exact (9f)
        plan = QuadrupedPlan(t0=float(t), dt=dt, x=xsol, u=usol, contact=contact.copy(),
                             foot_pos_world=foot_ref_pos, foot_vel_world=foot_ref_vel)
        self.last_plan = plan
        pred = predicted_com(plan)
        max_slack = float(np.max(z[self.nxv + self.nuv:], initial=0.0))
        return MpcResult(True, status, plan, pred, iters, residual, cost, max_slack)

    def _collision_rows(
        self,
        t: float,
        xs: np.ndarray,
        quadrotor_traj: PredictedTrajectory | None,
        obstacles: list[Obstacle] | tuple[Obstacle, ...],
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """Normals (rows, 2) and lower bounds of the linearised (9c), (9d) half-spaces."""
        prm = self.params
        n, n_obs, dt = prm.horizon_n, prm.max_obstacles, prm.dt_s
        normals = np.zeros((n, 1 + n_obs, 2))
        lower = np.full((n, 1 + n_obs), -_INF)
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
            lower[:, 0] = np.where(dz >= prm.separation_r1_m, -_INF, lower[:, 0])
        obs = [o for o in obstacles]
        for o in obs:
            if not (np.all(np.isfinite(o.center_world)) and math.isfinite(o.radius_m)):
                return None, lower.ravel()
        obs.sort(key=lambda o: float(np.linalg.norm(np.asarray(o.center_world)[:2] - xs[0, 3:5])))
        for j, o in enumerate(obs[:n_obs]):
            c = np.tile(np.asarray(o.center_world, dtype=float)[:2], (n, 1))
            half_space(c, prm.obstacle_r2_m + o.radius_m, 1 + j)
        return normals.reshape(-1, 2), lower.ravel()
