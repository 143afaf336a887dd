"""Whole-body control of the A1: one small QP per tick turning the MPC plan into joint torques.

Decision variables (fixed size and sparsity, 30): x = [q_ddot (18, pinocchio order), lambda
(12: the world-frame contact force on each foot, Unitree leg order)]. Swing feet keep their
three force variables, bounded to zero, so the QP's structure never changes (warm start and
cached factorisation pattern).

Constraints (58 rows):
  * floating-base dynamics, unactuated rows:  M_u q_ddot + h_u = J_c,u^T lambda          (6)
  * stance feet do not accelerate:            J_i q_ddot + Jdot_i q_dot = 0    (3 per stance foot)
  * friction pyramid |f_x|, |f_y| <= mu f_z (paper (9e)), f_z in [f_min, f_max] ((9f)); swing
    feet: lambda_i = 0
  * torque limits through the actuated rows:  |M_a q_ddot + h_a - J_c,a^T lambda| <= tau_max
Costs (weighted least squares):
  * base linear acceleration = PD on the plan's CoM position/velocity + feed-forward
  * base angular acceleration = PD on the plan's orientation/angular velocity + feed-forward
  * swing-foot acceleration = PD on the plan's swing trajectory + feed-forward
  * lambda close to the MPC's ground reaction forces (rotated to world)
  * small regularisation of q_ddot
Torques tau = M_a q_ddot + h_a - J_c,a^T lambda. The LowCommand carries tau as feed-forward
and a short-horizon joint target (q + dq dt, dq + q_ddot dt) with small joint gains.

Safe behaviours, pure functions: :func:`stand_command` (PD to the stand posture with
gravity-compensating feed-forward) and :func:`damping_command` (kp = 0, kd = damping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import pinocchio as pin
import scipy.sparse as sp

from cabletow.bench_timing import summarise
from cabletow.math.so3 import euler_zyx_to_rot, rot_to_euler_zyx
from cabletow.models import a1
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadruped.kinematics import GRAVITY_M_S2, A1Kinematics, configuration, leg_velocity_columns
from cabletow.types import BaseState, LowCommand, QuadrupedPlan

_INF = 1e30  # OSQP's infinity
N_QDD = 18
N_LAM = 12
N_X = N_QDD + N_LAM
N_ROWS = 6 + 12 + 16 + 12 + 12


@parameters
class WbcParams:
    """Gains, weights and limits of :class:`WholeBodyController`."""

    control_dt_s: float = param(0.002, "s", (1e-4, 0.1))
    """Horizon of the joint target integration q + dq dt (the WBC period)."""
    kp_base_lin_1_s2: tuple[float, float, float] = param((60.0, 60.0, 100.0), "1/s^2", (0.0, 1e4))
    """CoM position gain (x, y, z world)."""
    kd_base_lin_1_s: tuple[float, float, float] = param((12.0, 12.0, 16.0), "1/s", (0.0, 1e3))
    """CoM velocity gain (x, y, z world)."""
    kp_base_ang_1_s2: tuple[float, float, float] = param((150.0, 150.0, 80.0), "1/s^2", (0.0, 1e4))
    """Orientation gain (roll, pitch, yaw body)."""
    kd_base_ang_1_s: tuple[float, float, float] = param((20.0, 20.0, 14.0), "1/s", (0.0, 1e3))
    """Angular velocity gain (roll, pitch, yaw body)."""
    kp_swing_1_s2: float = param(600.0, "1/s^2", (0.0, 1e4))
    """Swing-foot position gain."""
    kd_swing_1_s: float = param(40.0, "1/s", (0.0, 1e3))
    """Swing-foot velocity gain."""
    w_base_lin: float = param(10.0, "s^4/m^2", (0.0, 1e4))
    """Weight of the base linear acceleration task."""
    w_base_ang: float = param(10.0, "s^4/rad^2", (0.0, 1e4))
    """Weight of the base angular acceleration task."""
    w_swing: float = param(10.0, "s^4/m^2", (0.0, 1e4))
    """Weight of the swing-foot acceleration task."""
    w_force: float = param(0.01, "1/N^2", (0.0, 1e4))
    """Weight of the MPC-force tracking task."""
    w_qdd_reg: float = param(1e-4, "s^4/rad^2", (0.0, 1e4))
    """Regularisation of joint accelerations."""
    w_lam_reg: float = param(1e-6, "1/N^2", (0.0, 1e4))
    """Regularisation of contact forces (keeps P positive definite)."""
    friction_mu: float = param(0.6, UNITLESS, (0.01, 2.0))
    """Friction coefficient of the pyramid (paper mu_c, (9e))."""
    fz_min_n: float = param(2.0, "N", (0.0, 2000.0))
    """Minimum normal force of a stance foot ((9f))."""
    fz_max_n: float = param(250.0, "N", (0.0, 2000.0))
    """Maximum normal force of a stance foot ((9f)); below ``fz_min_n`` every QP is refused
    (``invalid_qp``: the gravity-compensation fallback)."""
    torque_limit_nm: float = param(a1.MOTOR_TORQUE_LIMIT_NM, "N m", (0.0, a1.MOTOR_TORQUE_LIMIT_NM))
    """|tau| bound."""
    kp_stance_nm_rad: float = param(5.0, "N m/rad", (0.0, 1000.0))
    """Joint position gain, stance legs."""
    kd_stance_nm_s_rad: float = param(1.0, "N m s/rad", (0.0, 100.0))
    """Joint velocity gain, stance legs."""
    kp_swing_nm_rad: float = param(20.0, "N m/rad", (0.0, 1000.0))
    """Joint position gain, swing legs (stiffer)."""
    kd_swing_nm_s_rad: float = param(1.5, "N m s/rad", (0.0, 100.0))
    """Joint velocity gain, swing legs."""
    osqp_eps_abs: float = param(1e-5, UNITLESS, (1e-10, 1.0))
    """OSQP absolute tolerance."""
    osqp_eps_rel: float = param(1e-5, UNITLESS, (1e-10, 1.0))
    """OSQP relative tolerance."""
    osqp_max_iter: int = param(400, UNITLESS, (1, 100_000))
    """OSQP iteration limit per tick; not converged is a failed QP (the fallback)."""
    osqp_rho: float = param(0.1, UNITLESS, (1e-6, 1e6))
    """OSQP ADMM step size rho."""


@dataclass(frozen=True)
class WbcResult:
    """Output of :meth:`WholeBodyController.step`."""

    ok: bool
    """True when the QP was solved and the command is the QP's."""
    status: str
    """OSQP status or the reason of a fallback ("invalid_input", "invalid_qp", ...)."""
    command: LowCommand
    """Joint command (always finite)."""
    contact_forces_world: np.ndarray
    """(4, 3) contact forces on the feet used for the torques, world [N] (0 for swing)."""
    qdd: np.ndarray
    """(18,) generalised accelerations, pinocchio order (zeros on fallback)."""


# ------------------------------------------------------------------------- plan sampling
@dataclass(frozen=True)
class PlanSample:
    """The plan at one instant (linear interpolation of states, ZOH of inputs)."""

    theta: np.ndarray
    p_com: np.ndarray
    omega_body: np.ndarray
    v_com_body: np.ndarray
    omega_dot_body: np.ndarray
    a_com_world: np.ndarray
    forces_body: np.ndarray
    contact: np.ndarray
    foot_pos: np.ndarray
    foot_vel: np.ndarray
    foot_acc: np.ndarray


def sample_plan(plan: QuadrupedPlan, t: float) -> PlanSample:
    """Interpolate ``plan`` at time t [s] (clamped to the horizon)."""
    n = plan.horizon
    s = min(max((t - plan.t0) / plan.dt, 0.0), float(n) - 1e-9)
    k = int(math.floor(s))
    a = s - k
    x0, x1 = plan.x[k], plan.x[k + 1]
    th0 = x0[0:3]
    z = np.exp(1j * (x1[0:3] - th0))
    dth = np.arctan2(z.imag, z.real)  # unwrap (np.angle)
    x = (1 - a) * x0 + a * x1
    r0, r1 = euler_zyx_to_rot(th0), euler_zyx_to_rot(th0 + dth)
    vw0, vw1 = r0 @ x0[9:12], r1 @ x1[9:12]
    fp = (1 - a) * plan.foot_pos_world[k] + a * plan.foot_pos_world[k + 1]
    fv = (1 - a) * plan.foot_vel_world[k] + a * plan.foot_vel_world[k + 1]
    return PlanSample(
        theta=th0 + a * dth, p_com=x[3:6], omega_body=x[6:9], v_com_body=x[9:12],
        omega_dot_body=(x1[6:9] - x0[6:9]) / plan.dt, a_com_world=(vw1 - vw0) / plan.dt,
        forces_body=plan.u[k, 0:12].reshape(4, 3), contact=np.asarray(plan.contact[k], bool),
        foot_pos=fp, foot_vel=fv,
        foot_acc=(plan.foot_vel_world[k + 1] - plan.foot_vel_world[k]) / plan.dt)


def _finite(*arrays) -> bool:
    """True when every element of ``arrays`` is finite (one sum over all of them)."""
    return math.isfinite(float(np.concatenate(arrays, axis=None).sum()))


def _so3_log(rot: np.ndarray) -> np.ndarray:
    return np.asarray(pin.log3(rot))


# ------------------------------------------------------------------------- safe behaviours
@parameters
class SafeParams:
    """Gains of the safe behaviours."""

    stand_kp_nm_rad: float = param(60.0, "N m/rad", (0.0, 1000.0))
    """Stand posture position gain."""
    stand_kd_nm_s_rad: float = param(3.0, "N m s/rad", (0.0, 100.0))
    """Stand posture velocity gain."""
    damping_kd_nm_s_rad: float = param(4.0, "N m s/rad", (0.0, 100.0))
    """Damping-mode velocity gain."""
    torque_limit_nm: float = param(a1.MOTOR_TORQUE_LIMIT_NM, "N m", (0.0, a1.MOTOR_TORQUE_LIMIT_NM))
    """|tau_ff| bound."""


def gravity_torques(kin: A1Kinematics, base: BaseState, contact: np.ndarray) -> np.ndarray:
    """Joint torques (Unitree order) [N m] holding the robot statically with its weight shared
    equally by the feet in ``contact``: tau = g_a(q) - J_a^T lambda."""
    q, _ = configuration(base)
    m, d = kin.model, kin.data
    g = pin.computeGeneralizedGravity(m, d, q)
    kin.update(q, np.zeros(m.nv))
    jac = kin.foot_jacobians_world()
    n = int(np.sum(contact))
    tau = g[6:].copy()
    if n > 0:
        f = np.array([0.0, 0.0, kin.mass_kg * GRAVITY_M_S2 / n])
        for i in np.flatnonzero(contact):
            tau -= jac[i][:, 6:].T @ f
    return a1.pin_to_unitree(tau)


def stand_command(base: BaseState, params: SafeParams = SafeParams(),
                  kin: A1Kinematics | None = None) -> LowCommand:
    """PD hold of the stand posture with gravity-compensating feed-forward (all four feet
    assumed on the ground). Non-finite state: joint PD only, no feed-forward."""
    kin = A1Kinematics() if kin is None else kin
    tau = np.zeros(12)
    if _finite(base.q, base.quat_wxyz, base.p_world) and np.dot(base.quat_wxyz, base.quat_wxyz) > 0:
        tau = gravity_torques(kin, base, np.ones(4, dtype=bool))
        if not _finite(tau):
            tau = np.zeros(12)
    lim = params.torque_limit_nm
    return LowCommand(t=float(base.t) if math.isfinite(base.t) else 0.0,
                      tau_ff=np.clip(tau, -lim, lim),
                      q_des=a1.STAND_JOINT_POSITIONS_RAD.copy(), dq_des=np.zeros(12),
                      kp=np.full(12, params.stand_kp_nm_rad), kd=np.full(12, params.stand_kd_nm_s_rad))


def damping_command(t: float = 0.0, params: SafeParams = SafeParams()) -> LowCommand:
    """Passive damping: kp = 0, kd = damping, no feed-forward."""
    return LowCommand(t=float(t) if math.isfinite(t) else 0.0, tau_ff=np.zeros(12),
                      q_des=np.zeros(12), dq_des=np.zeros(12), kp=np.zeros(12),
                      kd=np.full(12, params.damping_kd_nm_s_rad))


# ------------------------------------------------------------------------- the controller
class WholeBodyController:
    """Plan -> torques; see the module docstring. One OSQP problem, set up once."""

    def __init__(self, params: WbcParams = WbcParams(), kinematics: A1Kinematics | None = None,
                 safe: SafeParams = SafeParams()) -> None:
        self.params = params
        self.safe = safe
        self.kin = A1Kinematics() if kinematics is None else kinematics
        self.leg_cols = leg_velocity_columns()
        iu, ju = np.triu_indices(N_X)
        order = np.lexsort((iu, ju))          # CSC order: by column, then row
        self._p_rows, self._p_cols = iu[order], ju[order]
        self._a_rows = np.tile(np.arange(N_ROWS), N_X)
        self._a_cols = np.repeat(np.arange(N_X), N_ROWS)
        self._solver: osqp.OSQP | None = None
        self._prev_x: np.ndarray | None = None
        # Constant part of A: friction pyramid and lambda bounds.
        a_const = np.zeros((N_ROWS, N_X))
        mu = params.friction_mu
        for i in range(4):
            c = N_QDD + 3 * i
            r = 18 + 4 * i
            a_const[r, [c, c + 2]] = [1.0, -mu]
            a_const[r + 1, [c, c + 2]] = [-1.0, -mu]
            a_const[r + 2, [c + 1, c + 2]] = [1.0, -mu]
            a_const[r + 3, [c + 1, c + 2]] = [-1.0, -mu]
            a_const[34 + 3 * i:37 + 3 * i, c:c + 3] = np.eye(3)
        self._a_const = a_const
        # flat indices of the P (upper triangle) and A entries, in the CSC order above
        self._p_flat = self._p_rows * N_X + self._p_cols
        self._a_flat = self._a_rows * N_X + self._a_cols
        self._upper = np.triu(np.ones((N_QDD, N_QDD), dtype=bool))
        self._diag_qdd = np.arange(N_QDD)
        self._gains = tuple(np.asarray(g, dtype=float) for g in (
            params.kp_base_lin_1_s2, params.kd_base_lin_1_s, params.kp_base_ang_1_s2,
            params.kd_base_ang_1_s))
        # constant part of the cost Hessian (base and force tasks); with no swing foot the
        # q_ddot regularisation too (it is added after the swing tasks otherwise)
        hess = np.zeros((N_X, N_X))
        hess[0:3, 0:3] += params.w_base_lin * np.eye(3)
        hess[3:6, 3:6] += params.w_base_ang * np.eye(3)
        hess[N_QDD:, N_QDD:] += (params.w_force + params.w_lam_reg) * np.eye(N_LAM)
        self._hess_tasks = hess
        self._hess_stance = hess.copy()
        self._hess_stance[self._diag_qdd, self._diag_qdd] += params.w_qdd_reg
        self._per_contact: dict[tuple[bool, ...], tuple] = {}
        self.n_solves = 0
        self.n_failures = 0

    # --------------------------------------------------------------- QP data
    def _contact_data(self, contact: np.ndarray) -> tuple:
        """Per planned contact set (cached): (contact as a tuple, stance (4,) bool, stance per
        foot row (12,) bool, swing feet, constant bound rows lo/hi (58,), kp, kd (12,))."""
        key = tuple(bool(c) for c in contact)
        entry = self._per_contact.get(key)
        if entry is None:
            p = self.params
            stance = np.array(key, dtype=bool)
            s3 = np.repeat(stance, 3)
            lo = np.zeros(N_ROWS)
            hi = np.zeros(N_ROWS)
            lo[18:34] = -_INF
            hi[18:34] = 0.0
            lam_lo = np.zeros((4, 3))
            lam_hi = np.zeros((4, 3))
            lam_lo[stance] = [-_INF, -_INF, p.fz_min_n]
            lam_hi[stance] = [_INF, _INF, p.fz_max_n]
            lo[34:46], hi[34:46] = lam_lo.ravel(), lam_hi.ravel()
            kp = np.where(s3, p.kp_stance_nm_rad, p.kp_swing_nm_rad)
            kd = np.where(s3, p.kd_stance_nm_s_rad, p.kd_swing_nm_s_rad)
            entry = (key, stance, s3, np.flatnonzero(~stance).tolist(), lo, hi, kp, kd)
            self._per_contact[key] = entry
        return entry

    def _build(self, base: BaseState, ps: PlanSample):
        p = self.params
        kin = self.kin
        q, v = configuration(base)
        m, d = kin.model, kin.data
        mass_matrix = pin.crba(m, d, q)   # only its upper triangle is meaningful
        # triu(M) + triu(M, 1)^T, bit for bit (the + 0.0 included), in two numpy calls
        mass_matrix = np.where(self._upper, mass_matrix, mass_matrix.T)
        mass_matrix += 0.0
        h = pin.nonLinearEffects(m, d, q, v)
        kin.update(q, v, drift=True)
        jac = kin.foot_jacobians_world()          # (4, 3, 18)
        drift = kin.foot_drift_world()            # (4, 3)
        feet = kin.foot_positions_world()
        feet_vel = jac @ v
        pin.centerOfMass(m, d, q, v)
        com, vcom = d.com[0], d.vcom[0]
        rot = d.oMi[1].rotation
        omega = v[3:6]
        v_local = v[0:3]

        jc = jac.reshape(12, 18)
        a_mat = self._a_const.copy()
        a_mat[0:6, 0:N_QDD] = mass_matrix[0:6]
        a_mat[0:6, N_QDD:] = -jc[:, 0:6].T
        a_mat[6:18, 0:N_QDD] = jc
        a_mat[46:58, 0:N_QDD] = mass_matrix[6:]
        a_mat[46:58, N_QDD:] = -jc[:, 6:].T

        _, stance, s3, swing, lo_c, hi_c, _, _ = self._contact_data(ps.contact)
        lo = lo_c.copy()                          # rows 18:46 constant per contact set
        hi = hi_c.copy()
        lo[0:6] = hi[0:6] = -h[0:6]
        lo[6:18] = np.where(s3, -drift.ravel(), -_INF)
        hi[6:18] = np.where(s3, -drift.ravel(), _INF)
        tl = p.torque_limit_nm
        lo[46:58] = -tl - h[6:]
        hi[46:58] = tl - h[6:]

        # ---- tasks
        kp_lin, kd_lin, kp_ang, kd_ang = self._gains
        rot_d = euler_zyx_to_rot(ps.theta)
        v_com_d = rot_d @ ps.v_com_body
        a_lin = ps.a_com_world + kp_lin * (ps.p_com - com) + kd_lin * (v_com_d - vcom)
        rot_err = rot.T @ rot_d
        e_rot = _so3_log(rot_err)
        omega_d = rot_err @ ps.omega_body
        a_ang = ps.omega_dot_body + kp_ang * e_rot + kd_ang * (omega_d - omega)
        grad = np.zeros(N_X)
        # base: qdd[0:3] = R^T a_world - omega x v_local ; qdd[3:6] = omega_dot (body)
        (o0, o1, o2), (u0, u1, u2) = omega.tolist(), v_local.tolist()
        b_lin = rot.T @ a_lin - np.array([o1 * u2 - o2 * u1, o2 * u0 - o0 * u2, o0 * u1 - o1 * u0])
        grad[0:3] -= p.w_base_lin * b_lin
        grad[3:6] -= p.w_base_ang * a_ang
        if swing:
            hess = self._hess_tasks.copy()        # + w I on the base blocks, force block
            for i in swing:
                a_des = ps.foot_acc[i] + p.kp_swing_1_s2 * (ps.foot_pos[i] - feet[i]) \
                    + p.kd_swing_1_s * (ps.foot_vel[i] - feet_vel[i])
                ji = jac[i]
                hess[0:N_QDD, 0:N_QDD] += p.w_swing * ji.T @ ji
                grad[0:N_QDD] -= p.w_swing * ji.T @ (a_des - drift[i])
            hess[self._diag_qdd, self._diag_qdd] += p.w_qdd_reg
        else:
            hess = self._hess_stance.copy()       # the same, regularisation included
        lam_ref = (ps.forces_body @ rot_d.T) * stance[:, None]
        grad[N_QDD:] -= p.w_force * lam_ref.ravel()
        return hess, grad, a_mat, lo, hi, mass_matrix, h, jc, lam_ref

    # --------------------------------------------------------------- step
    def step(self, t: float, base: BaseState, plan: QuadrupedPlan) -> WbcResult:
        """Torque command at time t [s] for the estimated ``base`` following ``plan``."""
        p = self.params
        if not (math.isfinite(t) and _finite(base.q, base.dq, base.quat_wxyz, base.p_world,
                                             base.v_world, base.omega_body)
                and np.dot(base.quat_wxyz, base.quat_wxyz) > 1e-12
                and _finite(plan.x, plan.u, plan.foot_pos_world, plan.foot_vel_world)
                and math.isfinite(plan.dt) and plan.dt > 0 and plan.horizon >= 1):
            self.n_failures += 1
            return WbcResult(False, "invalid_input", damping_command(t, self.safe),
                             np.zeros((4, 3)), np.zeros(N_QDD))
        ps = sample_plan(plan, t)
        hess, grad, a_mat, lo, hi, mass_matrix, h, jc, lam_ref = self._build(base, ps)
        if not (_finite(hess, grad, a_mat, lo, hi) and np.all(lo <= hi)):
            return self._fallback(t, base, ps, "invalid_qp")
        px = hess.take(self._p_flat)            # = hess[self._p_rows, self._p_cols]
        ax = a_mat.take(self._a_flat)           # = a_mat[self._a_rows, self._a_cols]
        if self._solver is None:
            self._solver = osqp.OSQP()
            pm = sp.csc_matrix((px, (self._p_rows, self._p_cols)), shape=(N_X, N_X))
            am = sp.csc_matrix((ax, (self._a_rows, self._a_cols)), shape=(N_ROWS, N_X))
            # csc_matrix from COO drops nothing but may sum duplicates; our indices are unique
            pm = _dense_pattern(pm, self._p_rows, self._p_cols, px)
            am = _dense_pattern(am, self._a_rows, self._a_cols, ax)
            self._solver.setup(pm, grad, am, lo, hi, verbose=False, warm_starting=True,
                               polishing=False, eps_abs=p.osqp_eps_abs, eps_rel=p.osqp_eps_rel,
                               max_iter=p.osqp_max_iter, rho=p.osqp_rho, adaptive_rho=True)
        else:
            self._solver.update(q=grad, l=lo, u=hi, Px=px, Ax=ax)
        res = self._solver.solve(raise_error=False)
        self.n_solves += 1
        status = str(res.info.status)
        x = res.x
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED or x is None \
                or not _finite(x):
            return self._fallback(t, base, ps, status)
        qdd = np.asarray(x[0:N_QDD])
        lam = np.asarray(x[N_QDD:]).reshape(4, 3).copy()
        lam[~ps.contact] = 0.0   # bounded to zero; remove the solver's tolerance residue
        lam = lam.ravel()
        tau_pin = mass_matrix[6:] @ qdd + h[6:] - jc[:, 6:].T @ lam
        if not _finite(tau_pin):
            return self._fallback(t, base, ps, "non_finite_torque")
        tau = a1.pin_to_unitree(tau_pin)
        cmd = self._command(t, base, tau, a1.pin_to_unitree(qdd[6:]), ps.contact)
        return WbcResult(True, status, cmd, lam.reshape(4, 3).copy(), qdd.copy())

    def _command(self, t: float, base: BaseState, tau: np.ndarray, qdd_j: np.ndarray,
                 contact: np.ndarray) -> LowCommand:
        p = self.params
        dt = p.control_dt_s
        lim = p.torque_limit_nm
        q = np.asarray(base.q, float)
        dq = np.asarray(base.dq, float)
        kp, kd = self._contact_data(np.asarray(contact, bool))[6:8]
        return LowCommand(
            t=float(t), tau_ff=np.clip(tau, -lim, lim),
            q_des=q + dq * dt + 0.5 * qdd_j * dt * dt, dq_des=dq + qdd_j * dt,
            kp=kp.copy(), kd=kd.copy())

    def _fallback(self, t: float, base: BaseState, ps: PlanSample, status: str) -> WbcResult:
        """QP failed: gravity compensation with the plan's contact set (or the stand command
        if no foot is planned on the ground), flagged ok=False."""
        self.n_failures += 1
        self._solver = None  # rebuild next tick (clears a possibly bad warm start)
        contact = ps.contact if np.any(ps.contact) else np.asarray(base.contact, bool)
        if not np.any(contact):
            cmd = stand_command(base, self.safe, self.kin)
        else:
            tau = gravity_torques(self.kin, base, contact)
            if not _finite(tau):
                cmd = damping_command(t, self.safe)
            else:
                cmd = self._command(t, base, tau, np.zeros(12), contact)
        forces = np.zeros((4, 3))
        n = int(np.sum(contact))
        if n:
            forces[contact, 2] = self.kin.mass_kg * GRAVITY_M_S2 / n
        return WbcResult(False, status, cmd, forces, np.zeros(N_QDD))


def _dense_pattern(mat: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray,
                   data: np.ndarray) -> sp.csc_matrix:
    """A CSC matrix storing every (rows, cols) entry explicitly (zeros included), so that
    OSQP's ``update(Px=..., Ax=...)`` with data in the same order always fits the pattern."""
    shape = mat.shape
    n_cols = shape[1]
    counts = np.bincount(cols, minlength=n_cols)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return sp.csc_matrix((data.astype(float), rows.astype(np.int64), indptr), shape=shape)


# ------------------------------------------------------------------------- helpers for tests
def standing_plan(base: BaseState, kin: A1Kinematics | None = None, horizon: int = 10,
                  dt: float = 0.02, contact: np.ndarray | None = None) -> QuadrupedPlan:
    """A constant plan holding ``base``'s pose with the weight shared by the stance feet
    (body-frame forces m g / n on each), for tests, benches and the 'stand' scenario."""
    kin = A1Kinematics() if kin is None else kin
    q, v = configuration(base)
    com, _ = kin.com(q, np.zeros(18))
    rot = kin.data.oMi[1].rotation.copy()
    kin.update(q, np.zeros(18))
    feet = kin.foot_positions_world()
    contact = np.ones(4, dtype=bool) if contact is None else np.asarray(contact, bool)
    roll, pitch, yaw = rot_to_euler_zyx(rot)
    x = np.zeros(24)
    x[0:3] = [roll, pitch, yaw]
    x[3:6] = com
    x[12:24] = base.q
    u = np.zeros(24)
    n = max(int(np.sum(contact)), 1)
    f_world = np.array([0.0, 0.0, kin.mass_kg * GRAVITY_M_S2 / n])
    for i in np.flatnonzero(contact):
        u[3 * i:3 * i + 3] = rot.T @ f_world
    return QuadrupedPlan(t0=float(base.t), dt=dt, x=np.tile(x, (horizon + 1, 1)),
                         u=np.tile(u, (horizon, 1)), contact=np.tile(contact, (horizon, 1)),
                         foot_pos_world=np.tile(feet, (horizon + 1, 1, 1)),
                         foot_vel_world=np.zeros((horizon + 1, 4, 3)))


def bench_wbc(n: int = 1000) -> dict:
    """Timing of :meth:`WholeBodyController.step` on a standing plan with small state noise."""
    import time

    rng = np.random.default_rng(0)
    kin = A1Kinematics()
    base0 = BaseState(t=0.0, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.array([0, 0, 0.3]),
                      v_world=np.zeros(3), omega_body=np.zeros(3),
                      q=a1.STAND_JOINT_POSITIONS_RAD.copy(), dq=np.zeros(12),
                      contact=np.ones(4, bool))
    plan = standing_plan(base0, kin)
    dut = WholeBodyController(kinematics=kin)
    times, oks = [], 0
    for k in range(n):
        base = BaseState(t=k * 0.002, quat_wxyz=np.array([1.0, 0, 0, 0]),
                         p_world=np.array([0, 0, 0.3]) + rng.normal(0, 0.002, 3),
                         v_world=rng.normal(0, 0.02, 3), omega_body=rng.normal(0, 0.02, 3),
                         q=a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.005, 12),
                         dq=rng.normal(0, 0.05, 12), contact=np.ones(4, bool))
        t0 = time.perf_counter()
        r = dut.step(min(k * 0.002, 0.15), base, plan)
        times.append(time.perf_counter() - t0)
        oks += r.ok
    return {"quadruped_wbc.step": summarise(times, warmup=50, n_variables=N_X, n_constraints=N_ROWS,
                                            n_stance=4, solved_fraction=oks / n)}
