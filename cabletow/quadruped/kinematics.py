"""Pinocchio helpers for the A1 used by the estimator, the observer and the WBC.

Conventions at this boundary: feet and joints in Unitree order (FR, FL, RR, RL), world ENU,
body FLU, quaternions (w, x, y, z). Inside: pinocchio's free-flyer configuration
q = [p_base (3), quat (x, y, z, w), joints (pin order)], velocity
v = [v_base (3, base frame), omega (3, base frame), dq (pin order)].
Foot frames are the centres of the foot spheres (radius ``a1.FOOT_RADIUS_M``).
"""

from __future__ import annotations

import math
import operator

import numpy as np
import pinocchio as pin

from cabletow.math.so3 import quat_to_rot, unit_vector
from cabletow.models import a1
from cabletow.models.physics import GRAVITY_M_S2  # noqa: F401 (re-exported)
from cabletow.types import BaseState


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (faster than np.cross for tiny arrays)."""
    a0, a1_, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1_ * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1_ * b0
    return out


def configuration(base: BaseState) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio (q, v) of a :class:`BaseState` (see the module docstring)."""
    quat = unit_vector(np.asarray(base.quat_wxyz, dtype=float))
    rot = quat_to_rot(quat)
    q = np.empty(19)
    q[0:3] = base.p_world
    q[3:7] = quat[_XYZW]
    q[7:] = np.asarray(base.q)[a1.PIN_TO_UNITREE]       # a1.unitree_to_pin
    v = np.empty(18)
    v[0:3] = rot.T @ np.asarray(base.v_world, dtype=float)
    v[3:6] = base.omega_body
    v[6:] = np.asarray(base.dq)[a1.PIN_TO_UNITREE]
    return q, v


_XYZW = np.array([1, 2, 3, 0])


def leg_velocity_columns() -> np.ndarray:
    """(4, 3) indices into pinocchio's v of each leg's (hip, thigh, calf), Unitree leg order."""
    return 6 + a1.UNITREE_TO_PIN.reshape(4, 3)


class A1Kinematics:
    """Foot positions/Jacobians in world, CoM and the dynamics terms for one configuration.

    Call :meth:`update` with a BaseState (or pinocchio q, v), then read the results. Owns
    one pinocchio ``Data``; not thread-safe.
    """

    def __init__(self, model: pin.Model | None = None) -> None:
        self.model = a1.pinocchio_model() if model is None else model
        self.data = self.model.createData()
        self._body_data = self.model.createData()
        self.foot_ids = [self.model.getFrameId(f) for f in a1.FOOT_FRAMES]
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self.leg_cols = leg_velocity_columns()
        self.q = pin.neutral(self.model)
        self.v = np.zeros(self.model.nv)
        self._q_body = pin.neutral(self.model)
        self._zero_v = np.zeros(self.model.nv)
        # each leg's (hip, thigh, calf) are consecutive in pinocchio's v: first column per foot
        if not np.all(np.diff(self.leg_cols, axis=1) == 1):
            raise ValueError("A1Kinematics: a leg's joints are not consecutive in the model")
        self._foot_leg_col0 = [(fid, int(cols[0])) for fid, cols in zip(self.foot_ids, self.leg_cols)]
        # feet_in_body_motion: one (q, v) buffer of the trunk-at-origin configuration, its base
        # pose and linear velocity left at identity / zero
        nq = self.model.nq
        self._qv_body = np.concatenate((pin.neutral(self.model), np.zeros(self.model.nv)))
        self._q_motion, self._v_motion = self._qv_body[:nq], self._qv_body[nq:]
        self._motion_data = self.model.createData()

    # ------------------------------------------------------------------ world quantities
    def update(self, q: np.ndarray, v: np.ndarray, drift: bool = False) -> None:
        """Kinematics at (q, v): placements, joint Jacobians; with ``drift`` also the
        second-order kinematics at zero acceleration (for :meth:`foot_drift_world`)."""
        self.q, self.v = q, v
        m, d = self.model, self.data
        if drift:
            pin.forwardKinematics(m, d, q, v, self._zero_v)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)

    def update_base(self, base: BaseState, drift: bool = False) -> None:
        q, v = configuration(base)
        self.update(q, v, drift)

    def foot_positions_world(self) -> np.ndarray:
        """(4, 3) foot-sphere centres, world [m]."""
        return np.array([self.data.oMf[i].translation for i in self.foot_ids])

    def foot_jacobians_world(self) -> np.ndarray:
        """(4, 3, 18) linear foot Jacobians, LOCAL_WORLD_ALIGNED (world axes) [m/rad, -]."""
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return np.array([pin.getFrameJacobian(self.model, self.data, i, rf)[:3]
                         for i in self.foot_ids])

    def foot_drift_world(self) -> np.ndarray:
        """(4, 3) classical foot acceleration at zero q_ddot (J_dot q_dot), world [m/s^2].
        Requires :meth:`update` with ``drift=True``."""
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return np.array([pin.getFrameClassicalAcceleration(self.model, self.data, i, rf).linear
                         for i in self.foot_ids])

    def foot_velocities_world(self) -> np.ndarray:
        """(4, 3) foot velocities, world [m/s] (J v)."""
        return self.foot_jacobians_world() @ self.v

    def com(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM position and velocity, world [m], [m/s] (uses its own pass of pinocchio)."""
        pin.centerOfMass(self.model, self.data, q, v)
        return self.data.com[0].copy(), self.data.vcom[0].copy()

    def centroidal_inertia_body(self, q: np.ndarray) -> np.ndarray:
        """Composite rigid-body inertia about the CoM, in body axes [kg m^2] (3, 3)."""
        v0 = np.zeros(self.model.nv)
        pin.ccrba(self.model, self.data, q, v0)
        i_world = self.data.Ig.inertia  # world-aligned axes at the CoM
        rot = self.data.oMi[1].rotation
        return rot.T @ i_world @ rot

    # ------------------------------------------------------------------ body-frame legs
    def feet_in_body(self, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Leg kinematics relative to the trunk: foot positions in body axes (4, 3) [m] and,
        per leg, the 3x3 Jacobian of that foot w.r.t. its (hip, thigh, calf) [m/rad]
        (4, 3, 3), Unitree order. Depends on the joint angles only."""
        m, d = self.model, self._body_data
        qb = self._q_body
        qb[7:] = a1.unitree_to_pin(q_joints)
        pin.computeJointJacobians(m, d, qb)   # also the joint placements
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        place, frame_jac = pin.updateFramePlacement, pin.getFrameJacobian
        pos = []
        jac = []
        for fid, c0 in self._foot_leg_col0:  # only the 4 foot frames are placed
            pos.append(place(m, d, fid).translation)
            jac.append(frame_jac(m, d, fid, rf)[:3, c0:c0 + 3])  # the leg's 3 columns
        return np.array(pos), np.array(jac)

    def feet_in_body_motion(self, q_joints: list[float], dq_joints: list[float],
                            omega_body: list[float], point_offset: list[float] | None = None
                            ) -> tuple[list[list[float]], ...]:
        """Foot positions and velocities relative to the trunk, body axes, on Python floats:
        ``(pos, vel)``, each 4 lists ``[x, y, z]`` (Unitree leg order), with
        pos_i = r_i(q) [m] (as :meth:`feet_in_body`) and
        vel_i = omega x r_i + J_i(q) dq_i [m/s] (the foot's velocity seen from a non-moving
        trunk origin, with the trunk rotating at ``omega_body``).
        Inputs: the 12 joint angles [rad] and rates [rad/s] (Unitree order) and the trunk rate
        [rad/s] (body), as float sequences. One pinocchio pass (forwardKinematics at the
        trunk-at-origin configuration with v = [0, omega, dq]); the foot's velocity is the
        linear part of its LOCAL_WORLD_ALIGNED frame velocity, equal to J_i dq_i + omega x r_i
        up to rounding. With ``point_offset`` (body axes [m]) the velocities are those of the
        point at that offset from each foot frame, moving with the foot's link (e.g. the
        contact point of a rolling foot), and a third list holds that point's velocity
        relative to the foot frame, w_i x offset (w_i the link's angular velocity) [m/s]."""
        m, d = self.model, self._motion_data
        self._qv_body[7:] = [*_pin_order(q_joints), 0.0, 0.0, 0.0, *omega_body, *_pin_order(dq_joints)]
        pin.forwardKinematics(m, d, self._q_motion, self._v_motion)
        place, frame_vel = pin.updateFramePlacement, pin.getFrameVelocity
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        pos, vel, rel = [], [], []
        for fid in self.foot_ids:  # only the 4 foot frames are placed
            pos.append(place(m, d, fid).translation.tolist())
            fv = frame_vel(m, d, fid, rf)
            if point_offset is None:
                vel.append(fv.linear.tolist())
                continue
            ox, oy, oz = point_offset
            vx, vy, vz = fv.linear.tolist()
            wx, wy, wz = fv.angular.tolist()
            rx, ry, rz = wy * oz - wz * oy, wz * ox - wx * oz, wx * oy - wy * ox
            vel.append([vx + rx, vy + ry, vz + rz])
            rel.append((rx, ry, rz))
        return (pos, vel) if point_offset is None else (pos, vel, rel)


_pin_order = operator.itemgetter(*a1.PIN_TO_UNITREE.tolist())   # a1.unitree_to_pin on a list
