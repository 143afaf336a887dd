"""The error-state model (4) against the nonlinear model (2) over one step."""

import numpy as np
import pytest

from cabletow.math.so3 import Exp, Log, quat_to_rot, rot_to_quat
from cabletow.quadrotor.mpc import attitude_error, discretise, error_state
from cabletow.quadrotor.reference import flat_reference
from tests.quadrotor.quadrotor_sim_helpers import make_state, step_plant

DT = 0.05


def _const_accel_ref():
    acc = np.array([1.0, -0.5, 0.3])
    ts = np.array([0.0, DT])
    p0, v0 = np.array([0.2, 0.1, 1.0]), np.array([0.5, 0.2, 0.0])
    p = p0 + np.outer(ts, v0) + 0.5 * np.outer(ts**2, acc)
    v = v0 + np.outer(ts, acc)
    return flat_reference(0.0, DT, p, v, np.tile(acc, (2, 1)), np.zeros((2, 3)), yaw_rad=0.4)


def _circle_ref():
    w, r = 1.5, 1.0
    ts = np.array([0.0, DT])
    p = np.column_stack([r * np.cos(w * ts), r * np.sin(w * ts), np.ones(2)])
    v = np.column_stack([-r * w * np.sin(w * ts), r * w * np.cos(w * ts), np.zeros(2)])
    a = np.column_stack([-r * w * w * np.cos(w * ts), -r * w * w * np.sin(w * ts), np.zeros(2)])
    j = np.column_stack([r * w**3 * np.sin(w * ts), -r * w**3 * np.cos(w * ts), np.zeros(2)])
    return flat_reference(0.0, DT, p, v, a, j, yaw_rad=0.0)


def _residual(ref, eps, order, direction):
    dp, dv, dR, du = direction[:3], direction[3:6], direction[6:9], direction[9:]
    p0 = ref.p[0] + eps * dp
    v0 = ref.v[0] + eps * dv
    R0 = ref.R[0] @ Exp(eps * dR)
    a = ref.thrust_accel[0] + eps * du[0]
    w = ref.omega[0] + eps * du[1:]
    p1, v1, R1 = step_plant(p0, v0, R0, a, w, DT, substeps=400)        # nonlinear (2)
    x1_true = np.concatenate([p1, v1 - ref.v[1], Log(ref.R[1].T @ R1)])
    Ad, Bd, cd = discretise(ref, np.zeros(3), np.zeros(3), order)
    x0 = error_state(make_state(0.0, p0, v0, R0), ref, 0)
    x1_lin = Ad[0] @ x0 + Bd[0] @ (eps * du) + cd[0]                  # (4)
    return x1_true - x1_lin


@pytest.mark.parametrize("order", [1, 3])
def test_error_state_model_is_first_order_accurate(order):
    ref = _const_accel_ref()
    rng = np.random.default_rng(0)
    for _ in range(5):
        d = rng.normal(size=13)
        base = _residual(ref, 0.0, order, d)
        r1 = np.linalg.norm(_residual(ref, 1e-2, order, d) - base)
        r2 = np.linalg.norm(_residual(ref, 1e-3, order, d) - base)
        if order == 3:
            # constant thrust direction: series is exact, the remainder is the O(eps^2) nonlinearity
            assert r2 < r1 / 50.0
            assert r1 < 1e-3
        else:
            # Euler (4): remainder O(eps dt^2) + O(eps^2)
            assert r2 < 1e-3 * DT and r1 < 1e-2 * DT
    # the reference itself is consistent with (2) (zero error stays ~zero)
    assert np.linalg.norm(_residual(ref, 0.0, 3, np.zeros(13))) < 1e-9


def test_error_state_model_on_rotating_reference():
    ref = _circle_ref()
    assert np.linalg.norm(ref.omega[0]) > 0.1
    rng = np.random.default_rng(1)
    for _ in range(5):
        d = rng.normal(size=13)
        base = _residual(ref, 0.0, 3, d)
        r = np.linalg.norm(_residual(ref, 1e-3, 3, d) - base) / 1e-3
        # first-order error per unit perturbation: O(dt^2 |omega|) from the knot-frozen
        # reference; |d| ~ 3.6, so this is < 0.3 % of the perturbation's effect
        assert r < 1e-2
    assert np.linalg.norm(base) < 1e-3  # flat reference is dynamically consistent


def test_wrong_sign_would_be_detected():
    """Sanity check that the residual test can fail: flipping the dv <- dR coupling breaks it."""
    ref = _const_accel_ref()
    d = np.zeros(13)
    d[6:9] = [1.0, -0.5, 0.2]
    Ad, Bd, cd = discretise(ref, np.zeros(3), np.zeros(3), 3)
    x0 = np.concatenate([ref.p[0], np.zeros(3), 1e-3 * d[6:9]])
    good = Ad[0] @ x0 + cd[0]
    Ad[0][3:6, 6:9] *= -1
    bad = Ad[0] @ x0 + cd[0]
    p1, v1, R1 = step_plant(ref.p[0], ref.v[0], ref.R[0] @ Exp(1e-3 * d[6:9]), ref.thrust_accel[0],
                            ref.omega[0], DT, substeps=400)
    true_dv = v1 - ref.v[1]
    assert np.linalg.norm(good[3:6] - true_dv) < 0.1 * np.linalg.norm(bad[3:6] - true_dv)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-7, 1e-3, 0.5, 2.0, np.pi - 2e-3, np.pi - 5e-4, np.pi])
def test_attitude_error_equals_so3_log(angle):
    """The float version of (3d) in error_state is Log(R_ref^T R(q)) of cabletow.math.so3, for
    quaternions of any norm, near 0 and near pi (at pi the axis sign is arbitrary: compared
    as rotations)."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        axis = rng.normal(size=3)
        R_ref = Exp(rng.normal(size=3))
        q = rot_to_quat(R_ref @ Exp(angle * axis / np.linalg.norm(axis))) * rng.uniform(0.5, 2.0)
        want = Log(R_ref.T @ quat_to_rot(q))
        got = np.array(attitude_error(q.tolist(), R_ref.tolist()))
        if angle < np.pi:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
        else:
            np.testing.assert_allclose(Exp(got), Exp(want), rtol=0, atol=1e-11)
