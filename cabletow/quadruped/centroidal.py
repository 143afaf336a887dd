"""Centroidal dynamics with full kinematics of the A1 under uncertainty, paper (1a)-(1e).

State and input (paper III-B1, same layout as :class:`cabletow.types.QuadrupedPlan`)::

    x = col{theta, p, omega, v, q}   (24,)   theta: Z-Y-X Euler (roll, pitch, yaw) [rad]
                                              p: CoM position, world [m]
                                              omega: base angular velocity, body [rad/s]
                                              v: CoM linear velocity, body [m/s]
                                              q: joint positions, Unitree order [rad]
    u = col{f_1, f_2, f_3, f_4, v^j} (24,)   f_i: ground reaction force of foot i, body [N]
                                              v^j: joint velocities, Unitree order [rad/s]

Modelling choices (documented, tested in ``tests/quadruped_mpc``):

* ``I`` is the centroidal (composite rigid-body) rotational inertia about the CoM, expressed in
  the body frame, evaluated once at the nominal standing posture
  (:data:`cabletow.models.a1.STAND_JOINT_POSITIONS_RAD`) and held constant — the legs weigh
  little compared with the trunk, and the difference is absorbed by the observed tau_1. ``m``
  is the URDF's total mass.
* ``r_i(q)`` is the foot-frame position minus the CoM position, body frame, from pinocchio
  forward kinematics with the base at the origin (so it depends on q only); ``dr_i/dq`` is the
  foot frame Jacobian minus the CoM Jacobian (analytic, from pinocchio).
* (1d) is the paper's form ``v_dot = g(theta) + sum f_i / m + tau_2`` (no ``-omega x v``
  transport term: it matches the observer (7c), and tau_2 absorbs it). Set
  :attr:`CentroidalParams.include_transport_term` to add it.
* Discretisation: explicit Euler, ``x_{k+1} = x_k + dt f(x_k, u_k)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from cabletow.math.so3 import euler_zyx_to_quat, euler_zyx_to_rot, hat, quat_to_euler_zyx
from cabletow.models import a1
from cabletow.models.physics import GRAVITY_M_S2
from cabletow.params import UNITLESS, param, parameters
from cabletow.types import BaseState

NX = 24
NU = 24
GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY_M_S2])
"""Gravitational acceleration, world ENU [m/s^2]."""

# Slices into x and u.
TH, P, W, V, Q = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 24)
F, VJ = slice(0, 12), slice(12, 24)

_EX, _EY, _EZ = np.eye(3)


@parameters
class CentroidalParams:
    """Parameters of the centroidal model (1)."""

    include_transport_term: bool = param(False, UNITLESS)
    """Add ``-omega x v`` to (1d) (exact body-frame kinematics). Default: the paper's form."""
    gravity_m_s2: float = param(GRAVITY_M_S2, "m/s^2", (9.7, 9.9))
    """Magnitude of gravity in (1d)."""


class Kinematics(NamedTuple):
    """Leg kinematics at one joint configuration q (body frame, base at the origin)."""

    r: np.ndarray
    """(4, 3) foot position minus CoM, body [m]."""
    dr_dq: np.ndarray
    """(4, 3, 12) Jacobian of r_i w.r.t. q (Unitree order) [m/rad]."""
    com_b: np.ndarray
    """(3,) CoM position relative to the base link origin, body [m]."""
    dcom_dq: np.ndarray
    """(3, 12) Jacobian of com_b w.r.t. q [m/rad]."""


def rot_zyx_derivatives(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dR/droll, dR/dpitch, dR/dyaw."""
    cr, sr = np.cos(theta[0]), np.sin(theta[0])
    cp, sp = np.cos(theta[1]), np.sin(theta[1])
    cy, sy = np.cos(theta[2]), np.sin(theta[2])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    r = rz @ ry @ rx
    return r @ hat(_EX), rz @ ry @ hat(_EY) @ rx, hat(_EZ) @ r


def euler_rate_matrix(theta: np.ndarray) -> np.ndarray:
    """T(theta) of (1a): theta_dot = T(theta) omega_body (Z-Y-X Euler angles)."""
    cr, sr = np.cos(theta[0]), np.sin(theta[0])
    cp, tp = np.cos(theta[1]), np.tan(theta[1])
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def _euler_rate_jacobian(theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """d(T(theta) omega)/dtheta (3, 3)."""
    cr, sr = np.cos(theta[0]), np.sin(theta[0])
    cp, sp, tp = np.cos(theta[1]), np.sin(theta[1]), np.tan(theta[1])
    d_roll = np.array([[0.0, cr * tp, -sr * tp], [0.0, -sr, -cr], [0.0, cr / cp, -sr / cp]])
    c2 = 1.0 / (cp * cp)
    d_pitch = np.array([[0.0, sr * c2, cr * c2], [0.0, 0.0, 0.0], [0.0, sr * sp * c2, cr * sp * c2]])
    return np.column_stack([d_roll @ omega, d_pitch @ omega, np.zeros(3)])


class CentroidalModel:
    """The A1's centroidal dynamics with full kinematics (1), built from the URDF via pinocchio.

    Pure numerics: every method maps numbers to numbers; the only state is the pinocchio model
    and its scratch data (not shared between threads).
    """

    def __init__(self, params: CentroidalParams = CentroidalParams()) -> None:
        self.params = params
        self.model = a1.pinocchio_model()
        self.data = self.model.createData()
        self.foot_ids = [self.model.getFrameId(name) for name in a1.FOOT_FRAMES]
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self.gravity_world = np.array([0.0, 0.0, -params.gravity_m_s2])
        self.inertia_body = self.centroidal_inertia(a1.STAND_JOINT_POSITIONS_RAD)
        self.inertia_inv = np.linalg.inv(self.inertia_body)
        self.q_lower = a1.pin_to_unitree(self.model.lowerPositionLimit[7:]).copy()
        """Joint position lower limits, Unitree order [rad] (URDF)."""
        self.q_upper = a1.pin_to_unitree(self.model.upperPositionLimit[7:]).copy()
        """Joint position upper limits, Unitree order [rad] (URDF)."""
        self.dq_limit = np.minimum(
            a1.pin_to_unitree(self.model.velocityLimit[6:]), a1.MOTOR_VELOCITY_LIMIT_RAD_S
        )
        """Joint velocity limits, Unitree order [rad/s] (URDF and motor)."""

    # ------------------------------------------------------------------ kinematics
    def _q_pin(self, q: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], a1.unitree_to_pin(q)])

    def centroidal_inertia(self, q: np.ndarray) -> np.ndarray:
        """Composite rigid-body rotational inertia about the CoM, body frame, at q [kg m^2]."""
        pin.ccrba(self.model, self.data, self._q_pin(q), np.zeros(self.model.nv))
        return np.array(self.data.Ig.inertia)

    def kinematics(self, q: np.ndarray) -> Kinematics:
        """r_i(q) of (1c) and its Jacobian, plus the CoM offset from the base, at q."""
        qp = self._q_pin(q)
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, qp)
        pin.updateFramePlacements(m, d)
        com = np.array(pin.centerOfMass(m, d, qp, False))
        jcom = pin.jacobianCenterOfMass(m, d, qp, False)[:, 6:][:, a1.UNITREE_TO_PIN]
        r = np.empty((4, 3))
        dr = np.empty((4, 3, 12))
        for i, fid in enumerate(self.foot_ids):
            r[i] = d.oMf[fid].translation - com
            j = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3, 6:]
            dr[i] = j[:, a1.UNITREE_TO_PIN] - jcom
        return Kinematics(r, dr, com, np.array(jcom))

    # ------------------------------------------------------------------ dynamics (1)
    def f(
        self,
        x: np.ndarray,
        u: np.ndarray,
        tau_1: np.ndarray,
        tau_2: np.ndarray,
        kin: Kinematics | None = None,
    ) -> np.ndarray:
        """Continuous-time dynamics x_dot = f(x, u, tau_1, tau_2), (1a)-(1e)."""
        kin = self.kinematics(x[Q]) if kin is None else kin
        th, w, v = x[TH], x[W], x[V]
        forces = u[F].reshape(4, 3)
        rot = euler_zyx_to_rot(th)
        xdot = np.empty(NX)
        xdot[TH] = euler_rate_matrix(th) @ w  # (1a)
        xdot[P] = rot @ v  # (1b)
        moment = np.cross(kin.r, forces).sum(axis=0)
        iw = self.inertia_body @ w
        xdot[W] = self.inertia_inv @ (-np.cross(w, iw) + moment) + tau_1  # (1c)
        xdot[V] = rot.T @ self.gravity_world + forces.sum(axis=0) / self.mass_kg + tau_2  # (1d)
        if self.params.include_transport_term:
            xdot[V] -= np.cross(w, v)
        xdot[Q] = u[VJ]  # (1e)
        return xdot

    def jacobians(
        self, x: np.ndarray, u: np.ndarray, kin: Kinematics | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """df/dx (24, 24) and df/du (24, 24) of (1) (tau_1, tau_2 enter additively)."""
        kin = self.kinematics(x[Q]) if kin is None else kin
        th, w, v = x[TH], x[W], x[V]
        forces = u[F].reshape(4, 3)
        rot = euler_zyx_to_rot(th)
        d_rot = rot_zyx_derivatives(th)
        a = np.zeros((NX, NX))
        b = np.zeros((NX, NU))
        a[TH, TH] = _euler_rate_jacobian(th, w)
        a[TH, W] = euler_rate_matrix(th)
        a[P, TH] = np.column_stack([dr @ v for dr in d_rot])
        a[P, V] = rot
        iw = self.inertia_body @ w
        a[W, W] = self.inertia_inv @ (hat(iw) - hat(w) @ self.inertia_body)
        # d(r_i x f_i)/dq = -[f_i]x dr_i/dq
        dm_dq = -np.einsum("iab,ibq->aq", _skew_batch(forces), kin.dr_dq)
        a[W, Q] = self.inertia_inv @ dm_dq
        a[V, TH] = np.column_stack([dr.T @ self.gravity_world for dr in d_rot])
        if self.params.include_transport_term:
            a[V, W] = hat(v)
            a[V, V] = -hat(w)
        b[W, F] = self.inertia_inv @ np.hstack(list(_skew_batch(kin.r)))
        b[V, F] = np.tile(np.eye(3), (1, 4)) / self.mass_kg
        b[Q, VJ] = np.eye(12)
        return a, b

    def discrete(
        self, x: np.ndarray, u: np.ndarray, tau_1: np.ndarray, tau_2: np.ndarray, dt: float
    ) -> np.ndarray:
        """Explicit-Euler step of (1): the discrete f of (9b)."""
        return x + dt * self.f(x, u, tau_1, tau_2)

    # ------------------------------------------------------------------ feet
    def foot_positions_world(self, x: np.ndarray, kin: Kinematics | None = None) -> np.ndarray:
        """(4, 3) foot frame positions, world [m]: p + R r_i(q)."""
        kin = self.kinematics(x[Q]) if kin is None else kin
        return x[P] + kin.r @ euler_zyx_to_rot(x[TH]).T

    def foot_velocity_world(
        self, x: np.ndarray, u: np.ndarray, kin: Kinematics | None = None
    ) -> np.ndarray:
        """(4, 3) foot velocities, world [m/s]: R (v + omega x r_i + dr_i/dq v^j)."""
        kin = self.kinematics(x[Q]) if kin is None else kin
        rel = x[V] + np.cross(x[W], kin.r) + kin.dr_dq @ u[VJ]
        return rel @ euler_zyx_to_rot(x[TH]).T

    def foot_velocity_jacobians(
        self, x: np.ndarray, u: np.ndarray, kin: Kinematics | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """d(foot_velocity_world)/dx (4, 3, 24) and /du (4, 3, 24).

        The second-order kinematic term d(dr_i/dq v^j)/dq is dropped (Gauss-Newton-like);
        the constant term of a linearisation stays exact, so a converged SQP satisfies the
        nonlinear no-slip constraint.
        """
        kin = self.kinematics(x[Q]) if kin is None else kin
        th, w, v = x[TH], x[W], x[V]
        rot = euler_zyx_to_rot(th)
        d_rot = rot_zyx_derivatives(th)
        rel = v + np.cross(w, kin.r) + kin.dr_dq @ u[VJ]  # (4, 3)
        gx = np.zeros((4, 3, NX))
        gu = np.zeros((4, 3, NU))
        for j in range(3):
            gx[:, :, j] = rel @ d_rot[j].T
        gx[:, :, W] = -np.einsum("ab,ibc->iac", rot, _skew_batch(kin.r))
        gx[:, :, V] = rot
        gx[:, :, Q] = np.einsum("ab,bc,icq->iaq", rot, hat(w), kin.dr_dq)
        gu[:, :, VJ] = np.einsum("ab,ibq->iaq", rot, kin.dr_dq)
        return gx, gu

    # ------------------------------------------------------------------ conversions
    def state_from_base(self, base: BaseState) -> np.ndarray:
        """x of (1) from an estimated base state (CoM via pinocchio; v = body-frame CoM velocity)."""
        q = np.asarray(base.q, dtype=float)
        kin = self.kinematics(q)
        theta = quat_to_euler_zyx(base.quat_wxyz)
        rot = euler_zyx_to_rot(theta)
        w = np.asarray(base.omega_body, dtype=float)
        v_com_world = np.asarray(base.v_world, dtype=float) + rot @ (
            np.cross(w, kin.com_b) + kin.dcom_dq @ np.asarray(base.dq, dtype=float)
        )
        x = np.empty(NX)
        x[TH] = theta
        x[P] = np.asarray(base.p_world, dtype=float) + rot @ kin.com_b
        x[W] = w
        x[V] = rot.T @ v_com_world
        x[Q] = q
        return x

    def base_position_from_state(self, x: np.ndarray) -> np.ndarray:
        """Base link origin, world [m], of a state x (p minus the rotated CoM offset)."""
        kin = self.kinematics(x[Q])
        return x[P] - euler_zyx_to_rot(x[TH]) @ kin.com_b


def _skew_batch(a: np.ndarray) -> np.ndarray:
    """(n, 3, 3) skew matrices of the rows of a (n, 3)."""
    s = np.zeros((a.shape[0], 3, 3))
    s[:, 0, 1], s[:, 0, 2] = -a[:, 2], a[:, 1]
    s[:, 1, 0], s[:, 1, 2] = a[:, 2], -a[:, 0]
    s[:, 2, 0], s[:, 2, 1] = -a[:, 1], a[:, 0]
    return s


# --------------------------------------------------------------------------- batched (MPC)
class HorizonLinearisation(NamedTuple):
    """(1) and the foot velocities linearised at K knots (x_k, u_k), stacked along axis 0."""

    f: np.ndarray
    """(K, 24) x_dot at the knots (tau included)."""
    a: np.ndarray
    """(K, 24, 24) df/dx."""
    b: np.ndarray
    """(K, 24, 24) df/du."""
    foot_vel: np.ndarray
    """(K, 4, 3) foot velocities, world [m/s]."""
    gx: np.ndarray
    """(K, 4, 3, 24) d foot_vel / dx (second-order kinematic term dropped)."""
    gu: np.ndarray
    """(K, 4, 3, 24) d foot_vel / du."""
    foot_pos: np.ndarray
    """(K, 4, 3) foot positions, world [m]."""


def _rot_batch(th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (K,3,3) and dR/dtheta_j (K,3,3,3) (last axis j), Z-Y-X."""
    k = th.shape[0]
    cr, sr = np.cos(th[:, 0]), np.sin(th[:, 0])
    cp, sp = np.cos(th[:, 1]), np.sin(th[:, 1])
    cy, sy = np.cos(th[:, 2]), np.sin(th[:, 2])
    z, o = np.zeros(k), np.ones(k)
    rz = np.stack([np.stack([cy, -sy, z], -1), np.stack([sy, cy, z], -1), np.stack([z, z, o], -1)], 1)
    ry = np.stack([np.stack([cp, z, sp], -1), np.stack([z, o, z], -1), np.stack([-sp, z, cp], -1)], 1)
    rx = np.stack([np.stack([o, z, z], -1), np.stack([z, cr, -sr], -1), np.stack([z, sr, cr], -1)], 1)
    rzy = rz @ ry
    r = rzy @ rx
    d = np.empty((k, 3, 3, 3))
    d[..., 0] = r @ hat(_EX)
    d[..., 1] = rzy @ hat(_EY) @ rx
    d[..., 2] = hat(_EZ) @ r
    return r, d


def linearise_horizon(
    model: CentroidalModel,
    xs: np.ndarray,
    us: np.ndarray,
    tau_1: np.ndarray,
    tau_2: np.ndarray,
    kins: list[Kinematics],
) -> HorizonLinearisation:
    """Vectorised :meth:`CentroidalModel.f`, ``jacobians`` and foot velocity Jacobians at K knots."""
    k = xs.shape[0]
    th, p, w, v = xs[:, TH], xs[:, P], xs[:, W], xs[:, V]
    r = np.stack([kk.r for kk in kins])  # (K,4,3)
    dr = np.stack([kk.dr_dq for kk in kins])  # (K,4,3,12)
    forces = us[:, F].reshape(k, 4, 3)
    vj = us[:, VJ]
    rot, drot = _rot_batch(th)
    cr, sr = np.cos(th[:, 0]), np.sin(th[:, 0])
    cp, sp = np.cos(th[:, 1]), np.sin(th[:, 1])
    tp, ic = sp / cp, 1.0 / cp
    zero = np.zeros(k)
    tmat = np.stack(
        [np.stack([zero + 1, sr * tp, cr * tp], -1), np.stack([zero, cr, -sr], -1),
         np.stack([zero, sr * ic, cr * ic], -1)], 1)
    dt_roll = np.stack(
        [np.stack([zero, cr * tp, -sr * tp], -1), np.stack([zero, -sr, -cr], -1),
         np.stack([zero, cr * ic, -sr * ic], -1)], 1)
    c2 = ic * ic
    dt_pitch = np.stack(
        [np.stack([zero, sr * c2, cr * c2], -1), np.stack([zero, zero, zero], -1),
         np.stack([zero, sr * sp * c2, cr * sp * c2], -1)], 1)
    inertia, iinv, mass = model.inertia_body, model.inertia_inv, model.mass_kg
    g = model.gravity_world

    f = np.empty((k, NX))
    f[:, TH] = np.einsum("kab,kb->ka", tmat, w)  # (1a)
    f[:, P] = np.einsum("kab,kb->ka", rot, v)  # (1b)
    iw = w @ inertia.T
    moment = np.cross(r, forces).sum(axis=1)
    f[:, W] = (-np.cross(w, iw) + moment) @ iinv.T + tau_1  # (1c)
    f[:, V] = np.einsum("kba,b->ka", rot, g) + forces.sum(axis=1) / mass + tau_2  # (1d)
    if model.params.include_transport_term:
        f[:, V] -= np.cross(w, v)
    f[:, Q] = vj  # (1e)

    a = np.zeros((k, NX, NX))
    b = np.zeros((k, NX, NU))
    a[:, TH, 0] = np.einsum("kab,kb->ka", dt_roll, w)
    a[:, TH, 1] = np.einsum("kab,kb->ka", dt_pitch, w)
    a[:, TH, W] = tmat
    a[:, P, TH] = np.einsum("kabj,kb->kaj", drot, v)
    a[:, P, V] = rot
    sk_iw = _skew_batch(iw)
    sk_w = _skew_batch(w)
    a[:, W, W] = np.einsum("ab,kbc->kac", iinv, sk_iw - sk_w @ inertia)
    sk_f = _skew_batch(forces.reshape(-1, 3)).reshape(k, 4, 3, 3)
    a[:, W, Q] = -np.einsum("ab,kibc,kicq->kaq", iinv, sk_f, dr)
    a[:, V, TH] = np.einsum("kbaj,b->kaj", drot, g)
    if model.params.include_transport_term:
        a[:, V, W] = _skew_batch(v)
        a[:, V, V] = -sk_w
    sk_r = _skew_batch(r.reshape(-1, 3)).reshape(k, 4, 3, 3)
    b[:, W, F] = np.einsum("ab,kibc->kaic", iinv, sk_r).reshape(k, 3, 12)
    b[:, V, F] = np.tile(np.eye(3), (1, 4)) / mass
    b[:, Q, VJ] = np.eye(12)

    rel = v[:, None, :] + np.cross(w[:, None, :], r) + np.einsum("kiaq,kq->kia", dr, vj)
    foot_vel = np.einsum("kab,kib->kia", rot, rel)
    foot_pos = p[:, None, :] + np.einsum("kab,kib->kia", rot, r)
    gx = np.zeros((k, 4, 3, NX))
    gu = np.zeros((k, 4, 3, NU))
    gx[..., TH] = np.einsum("kabj,kib->kiaj", drot, rel)
    gx[..., W] = -np.einsum("kab,kibc->kiac", rot, sk_r)
    gx[..., V] = rot[:, None]
    gx[..., Q] = np.einsum("kab,kbc,kicq->kiaq", rot, sk_w, dr)
    gu[..., VJ] = np.einsum("kab,kibq->kiaq", rot, dr)
    return HorizonLinearisation(f, a, b, foot_vel, gx, gu, foot_pos)


def base_from_state(
    model: CentroidalModel, x: np.ndarray, dq: np.ndarray, t: float, contact: np.ndarray | None = None
) -> BaseState:
    """Inverse of :meth:`CentroidalModel.state_from_base` (joint velocities ``dq`` [rad/s])."""
    kin = model.kinematics(x[Q])
    rot = euler_zyx_to_rot(x[TH])
    w = x[W]
    v_base_world = rot @ x[V] - rot @ (np.cross(w, kin.com_b) + kin.dcom_dq @ dq)
    return BaseState(
        t=float(t),
        quat_wxyz=euler_zyx_to_quat(x[TH]),
        p_world=x[P] - rot @ kin.com_b,
        v_world=v_base_world,
        omega_body=w.copy(),
        q=x[Q].copy(),
        dq=np.asarray(dq, dtype=float).copy(),
        contact=np.ones(4, dtype=bool) if contact is None else np.asarray(contact, dtype=bool),
    )
