"""A tiny plant for the quadrotor tests: integrates (2) (ENU form) with ideal rate tracking."""

from __future__ import annotations

import numpy as np

from cabletow.math.so3 import Exp, project_to_so3, quat_to_rot, rot_to_quat
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.types import QuadrotorState

E3 = np.array([0.0, 0.0, 1.0])


def step_plant(p, v, R, a, w, dt, tau_1=np.zeros(3), tau_2=np.zeros(3), substeps=10):
    """(2a)-(2c): p' = v + tau_1, v' = -g e3 + a R e3 + tau_2, R' = R [w]x; semi-exact substeps."""
    h = dt / substeps
    for _ in range(substeps):
        R_mid = R @ Exp(w * h / 2)
        acc = -GRAVITY_M_S2 * E3 + a * (R_mid @ E3) + tau_2
        p = p + (v + 0.5 * acc * h + tau_1) * h
        v = v + acc * h
        R = project_to_so3(R @ Exp(w * h))
    return p, v, R


def make_state(t, p, v, R):
    return QuadrotorState(t, np.array(p, float), np.array(v, float), rot_to_quat(R), np.zeros(3),
                          True, True, False)


def state_R(state):
    return quat_to_rot(state.quat_wxyz)
