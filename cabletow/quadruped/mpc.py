"""The quadruped's MPC, problem (9), solved by SQP in real-time-iteration style with OSQP.

Each call of :meth:`QuadrupedMpc.solve` does one SQP iteration (RTI): it sets the references of
(9a) (:mod:`cabletow.quadruped.mpc_reference`: gait, footholds, x^d, u^d), linearises the
centroidal model with full kinematics (1) and the foot kinematics about the previous solution
shifted in time (first call: the measured state held) into the rows of (9b)-(9f) and the
half-spaces of (9c), (9d) (:mod:`cabletow.quadruped.mpc_model`), writes them into the QP of
fixed sparsity (:mod:`cabletow.quadruped.mpc_qp`, where the QP is written out) and solves it
warm-started.

Every solve is checked (input finite, bounds ordered, OSQP status solved, solution finite,
primal residual of the QP small); a failed solve returns ``ok=False`` and no plan: the shell
falls back on :func:`shifted_plan`, then :func:`stand_plan` (see
:meth:`QuadrupedMpc.fallback_plan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp

from cabletow.math.so3 import euler_zyx_to_rot
from cabletow.models import a1
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadruped.centroidal import (
    NU,
    NX,
    P,
    Q,
    TH,
    V,
    CentroidalModel,
    CentroidalParams,
    HorizonLinearisation,
    Kinematics,
    linearise_horizon,
)
from cabletow.quadruped.footholds import FootholdParams, FootholdPlanner, HeightFn
from cabletow.quadruped.gait import GaitParams, GaitScheduler
from cabletow.quadruped.mpc_model import collision_half_spaces, euler_dynamics, foot_velocity_rows, input_box
from cabletow.quadruped.mpc_plans import plan_force_world, predicted_com, shifted_plan, stand_plan
from cabletow.quadruped.mpc_qp import QpData, QpLayout
from cabletow.quadruped.mpc_reference import (
    MpcCommand,
    References,
    input_reference,
    reference_from_goal,
    state_reference,
)
from cabletow.types import BaseState, Obstacle, PredictedTrajectory, QuadrupedPlan

__all__ = ["MpcCommand", "MpcResult", "QpData", "QuadrupedMpc", "QuadrupedMpcParams", "plan_force_world",
           "predicted_com", "reference_from_goal", "shifted_plan", "stand_plan"]


@parameters
class QuadrupedMpcParams:
    """Parameters of the quadruped MPC (9). Weights are quadratic-cost diagonals."""

    horizon_n: int = param(10, UNITLESS, (5, 40))
    """Number of knots N."""
    dt_s: float = param(0.03, "s", (0.01, 0.05))
    """Knot spacing; also the node's solve period."""
    com_height_m: float = param(0.28, "m", (0.2, 0.34))
    """Nominal CoM height above the ground."""
    friction_mu: float = param(0.5, UNITLESS, (0.1, 1.2))
    """Friction coefficient mu_c of the pyramid (9e)."""
    f_max_n: float = param(250.0, "N", (50.0, 500.0))
    """Upper bound on the normal force of a stance foot."""
    separation_r1_m: float = param(0.7, "m", (0.0, 5.0))
    """Safe distance r_1 between the two robots' centres (9c)."""
    obstacle_r2_m: float = param(0.4, "m", (0.0, 5.0))
    """Safe x-y distance r_2 from the CoM to an obstacle's surface (9d)."""
    max_obstacles: int = param(4, UNITLESS, (0, 20))
    """Obstacle constraints allocated per knot (nearest ones used)."""
    slack_linear_weight: float = param(1e4, "1/m", (0.0, 1e8), tunable=True)
    """Linear penalty on the collision slacks."""
    slack_quadratic_weight: float = param(1e5, "1/m^2", (0.0, 1e8))
    """Quadratic penalty on the collision slacks."""
    weight_theta: tuple[float, float, float] = param((200.0, 200.0, 50.0), "1/rad^2", (0.0, 1e6))
    """Lx on (roll, pitch, yaw)."""
    weight_p: tuple[float, float, float] = param((100.0, 100.0, 300.0), "1/m^2", (0.0, 1e6))
    """Lx on CoM position."""
    weight_omega: tuple[float, float, float] = param((2.0, 2.0, 2.0), "s^2/rad^2", (0.0, 1e6))
    """Lx on base angular velocity."""
    weight_v: tuple[float, float, float] = param((10.0, 10.0, 10.0), "s^2/m^2", (0.0, 1e6))
    """Lx on CoM velocity."""
    weight_q: float = param(1.0, "1/rad^2", (0.0, 1e6))
    """Lx on joint positions (toward the stand posture)."""
    weight_force: float = param(1e-4, "1/N^2", (0.0, 1e6))
    """Lu on ground reaction forces (toward gravity compensation)."""
    weight_joint_velocity: float = param(1e-3, "s^2/rad^2", (0.0, 1e6))
    """Lu on joint velocities."""
    terminal_weight_scale: float = param(5.0, UNITLESS, (0.0, 1e3))
    """L_N = scale * Lx."""
    swing_feedback_gain_1_s: float = param(15.0, "1/s", (0.0, 100.0))
    """Position feedback of the swing-foot velocity constraint."""
    swing_feedback_max_m_s: float = param(0.5, "m/s", (0.0, 5.0))
    """Clip on the swing-foot position feedback velocity."""
    joint_limit_margin_rad: float = param(0.05, "rad", (0.0, 0.5))
    """Margin inside the URDF joint limits."""
    joint_velocity_limit_rad_s: float = param(a1.MOTOR_VELOCITY_LIMIT_RAD_S, "rad/s", (0.1, 100.0))
    """Joint velocity bound (also clipped to the URDF's)."""
    gait_speed_threshold_m_s: float = param(0.02, "m/s", (0.0, 1.0))
    """'auto' gait: trot while |v_cmd| (m/s) or |yaw_rate| (rad/s) exceeds this."""
    max_speed_m_s: float = param(0.6, "m/s", (0.0, 3.0))
    """Clip on the commanded speed."""
    osqp_max_iter: int = param(4000, UNITLESS, (1, 100000))
    """OSQP iteration limit."""
    osqp_eps_abs: float = param(1e-4, UNITLESS, (1e-10, 1.0))
    """OSQP absolute tolerance."""
    osqp_eps_rel: float = param(1e-4, UNITLESS, (1e-10, 1.0))
    """OSQP relative tolerance."""
    force_scale_n: float = param(30.0, "N", (1.0, 1000.0))
    """OSQP sees forces in units of this (and friction/force-box rows divided by it)."""
    osqp_check_termination: int = param(5, UNITLESS, (1, 1000))
    """OSQP checks convergence every this many iterations."""
    residual_tol: float = param(1e-2, UNITLESS, (1e-8, 1.0))
    """Accepted max constraint violation of the QP solution, in the SI unit of each row (force
    rows in units of force_scale_n)."""
    max_shift_failures: int = param(5, UNITLESS, (0, 1000))
    """Consecutive failures served by the shifted previous plan before standing."""
    gait: GaitParams = GaitParams()
    """The trot timing (the contact set C of (9e), (9f))."""
    footholds: FootholdParams = FootholdParams()
    """The Raibert footholds and swing curves of the foot references."""
    model: CentroidalParams = CentroidalParams()
    """The centroidal model (1)."""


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
        self._layout = QpLayout(params)
        self._solver = osqp.OSQP()
        self._solver.setup(
            *self._layout.osqp_matrices(),
            verbose=False, warm_starting=True, polishing=False, adaptive_rho=True,
            max_iter=params.osqp_max_iter, eps_abs=params.osqp_eps_abs, eps_rel=params.osqp_eps_rel,
            eps_prim_inf=1e-5, eps_dual_inf=1e-5, check_termination=params.osqp_check_termination,
        )
        self._dq_lim = np.minimum(self.model.dq_limit, params.joint_velocity_limit_rad_s)

    def retune(self, params: QuadrupedMpcParams) -> None:
        """Take ``params``, differing from the current ones in live-tunable fields only (the
        linear slack penalty, written into the QP's cost each solve)."""
        self.params = params
        self._layout.slack_lin = params.slack_linear_weight

    @property
    def nz(self) -> int:
        """Variables of the QP [-]."""
        return self._layout.nz

    @property
    def n_constraints(self) -> int:
        return self._layout.m

    # ------------------------------------------------------------------ fallbacks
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
        checked = self._checked_inputs(t, base, tau_1, tau_2, command)
        if isinstance(checked, str):
            return self._fail(checked)
        x0, tau_1, tau_2, cmd_v = checked
        ref, kin0 = self._references(t, x0, command, cmd_v, tau_2)
        xs, us = self._warm_trajectory(t, x0, ref.ud)
        lin = self._linearise(xs, us, tau_1, tau_2, kin0)
        if lin is None:
            return self._fail("linearisation_not_finite")
        c_dyn, foot_rhs = self._model_rows(lin, xs, us, ref)
        coll_n, coll_lo = collision_half_spaces(self.params, t, xs, quadrotor_traj, obstacles)
        if coll_n is None:
            return self._fail("invalid_collision_input")
        qp = self._qp(x0, c_dyn, foot_rhs, ref, coll_n, coll_lo)
        if qp is None:
            return self._fail("invalid_qp_data")
        self.last_qp = qp
        res = self._run_osqp(qp, xs, us)
        status = str(res.info.status)
        iters = int(res.info.iter)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            return self._fail(status, iters)
        if res.x is None or not np.all(np.isfinite(res.x)):
            return self._fail("solution_not_finite", iters)
        z = res.x * self._layout.col_scale
        residual = self._layout.residual(qp, z)
        if residual > self.params.residual_tol:
            return self._fail("residual_too_large", iters, residual)
        return self._accept(t, z, qp, ref, status, iters, residual)

    def _checked_inputs(self, t: float, base: BaseState, tau_1: np.ndarray, tau_2: np.ndarray,
                        command: MpcCommand) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | str:
        """(x0, tau_1, tau_2, commanded x-y velocity) as arrays, or the status of invalid input."""
        tau_1 = np.asarray(tau_1, dtype=float).reshape(3)
        tau_2 = np.asarray(tau_2, dtype=float).reshape(3)
        if not (math.isfinite(t) and _base_finite(base) and np.all(np.isfinite(tau_1))
                and np.all(np.isfinite(tau_2))):
            return "invalid_input"
        cmd_v = np.array(command.v_world_xy, dtype=float)
        if not (np.all(np.isfinite(cmd_v)) and math.isfinite(command.yaw_rate_rad_s)):
            return "invalid_command"
        x0 = self.model.state_from_base(base)
        if not np.all(np.isfinite(x0)):
            return "invalid_input"
        return x0, tau_1, tau_2, cmd_v

    def _commanded_motion(self, t: float, command: MpcCommand, cmd_v: np.ndarray) -> tuple[np.ndarray, float]:
        """Starts or stops the gait; returns the velocity (3,) [m/s] and yaw rate [rad/s] it
        walks at (ramped by its walk factor; the speed clipped at ``max_speed_m_s``)."""
        prm = self.params
        speed = float(np.linalg.norm(cmd_v))
        if speed > prm.max_speed_m_s:
            cmd_v *= prm.max_speed_m_s / speed
        moving = speed > prm.gait_speed_threshold_m_s or abs(command.yaw_rate_rad_s) > prm.gait_speed_threshold_m_s
        if command.gait == "trot" or (command.gait == "auto" and moving):
            self.gait.start(t)
        else:
            self.gait.stop(t)
        walk = self.gait.walk_factor(t) if command.gait != "stand" else 0.0
        return np.array([cmd_v[0], cmd_v[1], 0.0]) * walk, command.yaw_rate_rad_s * walk

    def _references(self, t: float, x0: np.ndarray, command: MpcCommand, cmd_v: np.ndarray,
                    tau_2: np.ndarray) -> tuple[References, Kinematics]:
        """Gait, footholds and the targets of (9a); also the kinematics at x0."""
        prm = self.params
        n, dt = prm.horizon_n, prm.dt_s
        v_eff, yaw_rate = self._commanded_motion(t, command, cmd_v)
        contact = self.gait.contact_schedule(t, dt, n)  # (N, 4) the set C per knot
        kin0 = self.model.kinematics(x0[Q])
        feet_now = self.model.foot_positions_world(x0, kin0)
        self.footholds.update(feet_now, self.gait.contact(t))
        foot_pos, foot_vel = self.footholds.plan(
            self.gait, t, dt, n, x0[P], x0[TH][2], euler_zyx_to_rot(x0[TH]) @ x0[V], v_eff, yaw_rate)
        xd = state_reference(x0, command, v_eff, yaw_rate, n, dt, prm.com_height_m, self.footholds.ground_height)
        ud = input_reference(xd, contact, tau_2, self.model.mass_kg, self.model.gravity_world)
        return References(xd, ud, contact, foot_pos, foot_vel), kin0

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
        nxv, nuv = self._layout.nxv, self._layout.nuv
        px = self.prev_z[: nxv].reshape(n + 1, NX)
        pu = self.prev_z[nxv: nxv + nuv].reshape(n, NU)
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

    def _linearise(self, xs: np.ndarray, us: np.ndarray, tau_1: np.ndarray, tau_2: np.ndarray,
                   kin0: Kinematics) -> HorizonLinearisation | None:
        """(1) and the foot velocities linearised at knots 0..N-1 of (xs, us); None if not finite."""
        n = self.params.horizon_n
        kins = [kin0] + [self.model.kinematics(xs[k, Q]) for k in range(1, n)]
        lin = linearise_horizon(self.model, xs[:n], us, tau_1, tau_2, kins)
        if not (np.all(np.isfinite(lin.a)) and np.all(np.isfinite(lin.f)) and np.all(np.isfinite(lin.gx))):
            return None
        return lin

    def _model_rows(self, lin: HorizonLinearisation, xs: np.ndarray, us: np.ndarray,
                    ref: References) -> tuple[np.ndarray, np.ndarray]:
        """Writes the A values of the dynamics (9b) and foot velocity rows; returns their
        right-hand sides."""
        prm = self.params
        ad, bd, c_dyn = euler_dynamics(lin, xs, us, prm.dt_s)
        gx, gu, foot_rhs = foot_velocity_rows(lin, xs, us, ref.contact, ref.foot_pos, ref.foot_vel,
                                              prm.swing_feedback_gain_1_s, prm.swing_feedback_max_m_s)
        self._layout.write_dynamics(ad, bd, gx, gu)
        return c_dyn, foot_rhs

    def _qp(self, x0: np.ndarray, c_dyn: np.ndarray, foot_rhs: np.ndarray, ref: References,
            coll_n: np.ndarray, coll_lo: np.ndarray) -> QpData | None:
        """Bounds, collision rows and cost of this iteration's QP; None if it is not valid."""
        prm, layout = self.params, self._layout
        ulo, uhi = input_box(ref.contact, prm.f_max_n, self._dq_lim)
        qlo = np.minimum(self.model.q_lower + prm.joint_limit_margin_rad, x0[Q])
        qhi = np.maximum(self.model.q_upper - prm.joint_limit_margin_rad, x0[Q])
        layout.write_collision(coll_n)
        lo, hi = layout.bounds(x0, c_dyn, foot_rhs, ulo, uhi, qlo, qhi, coll_lo)
        qv, const = layout.linear_cost(ref.xd, ref.ud)
        return layout.qp_data(qv, lo, hi, const)

    def _run_osqp(self, qp: QpData, xs: np.ndarray, us: np.ndarray) -> object:
        """OSQP on ``qp``, warm-started from the linearisation point unless this is a fresh start."""
        layout = self._layout
        self._solver.update(**layout.osqp_update(qp))
        if self.prev_z is not None:
            zw = np.concatenate([xs.ravel(), us.ravel(), np.zeros(layout.ns)])
            self._solver.warm_start(x=zw / layout.col_scale)
        res = self._solver.solve(raise_error=False)
        self.last_osqp_time_s = float(res.info.solve_time + res.info.update_time)
        return res

    def _accept(self, t: float, z: np.ndarray, qp: QpData, ref: References, status: str, iters: int,
                residual: float) -> MpcResult:
        """The accepted solution as the new plan, warm start and linearisation point."""
        n, dt = self.params.horizon_n, self.params.dt_s
        nxv, nuv = self._layout.nxv, self._layout.nuv
        z[nxv + nuv:] = np.maximum(z[nxv + nuv:], 0.0)  # slacks >= 0 up to eps
        cost = float(0.5 * z @ (qp.p @ z) + qp.q @ z + qp.const)
        self.prev_z = z.copy()
        self.prev_t0 = float(t)
        self.consecutive_failures = 0
        xsol = z[: nxv].reshape(n + 1, NX).copy()
        usol = z[nxv: nxv + nuv].reshape(n, NU).copy()
        usol[:, :12] = np.where(np.repeat(ref.contact, 3, axis=1), usol[:, :12], 0.0)  # exact (9f)
        plan = QuadrupedPlan(t0=float(t), dt=dt, x=xsol, u=usol, contact=ref.contact.copy(),
                             foot_pos_world=ref.foot_pos, foot_vel_world=ref.foot_vel)
        self.last_plan = plan
        pred = predicted_com(plan)
        max_slack = float(np.max(z[nxv + nuv:], initial=0.0))
        return MpcResult(True, status, plan, pred, iters, residual, cost, max_slack)
