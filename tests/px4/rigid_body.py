"""Test-only quadrotor physics: a rigid body with collective thrust, body torque and a flat floor.

The real plant is MuJoCo (``cabletow/sim/plant.py``); this exists so the PX4 tests stand alone.
"""

from __future__ import annotations

import numpy as np

from cabletow.math import so3
from cabletow.models.quadrotor import DEFAULT, GRAVITY_M_S2, QuadrotorModel
from cabletow.types import QuadrotorState


class RigidBody:
    """Semi-implicit Euler at ``dt_s``; floor at z = 0 (inelastic, stops the body)."""

    def __init__(self, model: QuadrotorModel = DEFAULT, p0=(0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 extra_mass_kg: float = 0.0) -> None:
        self.model = model
        self.mass = model.mass_kg + extra_mass_kg
        self.J = np.asarray(model.inertia_kg_m2, dtype=float)
        self.p = np.array(p0, dtype=float)
        self.v = np.zeros(3)
        self.q = so3.euler_zyx_to_quat((0.0, 0.0, yaw_rad))
        self.w = np.zeros(3)
        self.specific_force = np.array([0.0, 0.0, GRAVITY_M_S2])
        self.external_force_world = np.zeros(3)
        """A pull on the body (a cable), world [N]; the accelerometer feels it."""

    def state(self, t: float) -> QuadrotorState:
        return QuadrotorState(t=t, p_world=self.p.copy(), v_world=self.v.copy(),
                              quat_wxyz=self.q.copy(), omega_body=self.w.copy())

    def step(self, dt: float, thrust_n: float, torque_nm: np.ndarray) -> None:
        r = so3.quat_to_rot(self.q)
        a = (r[:, 2] * thrust_n + self.external_force_world) / self.mass - np.array([0.0, 0.0, GRAVITY_M_S2])
        on_floor = self.p[2] <= 0.0 and a[2] <= 0.0
        if on_floor:
            a = np.zeros(3)
            self.v[:] = 0.0
            self.w[:] = 0.0
            self.p[2] = 0.0
        else:
            self.v += a * dt
            self.p += self.v * dt
            wd = (np.asarray(torque_nm) - np.cross(self.w, self.J * self.w)) / self.J
            self.w += wd * dt
            dq = 0.5 * so3.quat_multiply(self.q, np.array([0.0, *self.w]))
            self.q = so3.quat_normalize(self.q + dq * dt)
            if self.p[2] < 0.0:
                self.p[2] = 0.0
                self.v[:] = 0.0
        self.specific_force = r.T @ (a + np.array([0.0, 0.0, GRAVITY_M_S2]))
