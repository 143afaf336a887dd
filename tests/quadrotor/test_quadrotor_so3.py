import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cabletow.math.so3 import Exp, Exp_batch, Log, hat, quat_to_rot, right_jacobian, rot_to_quat, vee


def _is_rot(R):
    return np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)


vec = st.lists(st.floats(-1, 1), min_size=3, max_size=3).map(np.array)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(vec, st.floats(0.0, np.pi - 1e-9))
def test_exp_log_roundtrip_random(axis, angle):
    if np.linalg.norm(axis) < 1e-3:
        return
    w = axis / np.linalg.norm(axis) * angle
    R = Exp(w)
    assert _is_rot(R)
    assert np.allclose(Log(R), w, atol=1e-7)
    assert np.allclose(Exp(Log(R)), R, atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-8, 1e-6, 1e-4])
def test_small_angles(angle):
    w = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]) * angle
    assert np.allclose(Log(Exp(w)), w, atol=1e-15 + 1e-10 * angle)
    assert np.allclose(Exp(w), np.eye(3) + hat(w), atol=angle**2 + 1e-16)


@pytest.mark.parametrize("delta", [0.0, 1e-10, 1e-7, 1e-5, 1e-3, 1e-2])
@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [-1, 2, 0.5]])
def test_near_pi(delta, axis):
    n = np.array(axis, float) / np.linalg.norm(axis)
    R = Exp(n * (np.pi - delta))
    w = Log(R)
    assert np.isclose(np.linalg.norm(w), np.pi - delta, atol=1e-6)
    assert np.allclose(Exp(w), R, atol=1e-8)


def test_hat_vee_and_quat_roundtrip():
    rng = np.random.default_rng(1)
    for _ in range(100):
        w = rng.normal(size=3)
        assert np.allclose(vee(hat(w)), w)
        assert np.allclose(hat(w) @ np.array([1.0, 2, 3]), np.cross(w, [1.0, 2, 3]))
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = quat_to_rot(q)
        assert _is_rot(R)
        q2 = rot_to_quat(R)
        assert np.allclose(q2, q * np.sign(q[0]), atol=1e-10)


def test_quat_convention_body_to_world():
    # 90 deg yaw: body x (forward) points to world +y
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert np.allclose(quat_to_rot(q) @ [1, 0, 0], [0, 1, 0])


def test_right_jacobian_and_batch():
    rng = np.random.default_rng(2)
    for _ in range(20):
        w = rng.normal(size=3)
        dw = 1e-6 * rng.normal(size=3)
        lhs = Exp(w + dw)
        rhs = Exp(w) @ Exp(right_jacobian(w) @ dw)
        assert np.allclose(lhs, rhs, atol=1e-11)
    W = rng.normal(size=(7, 3))
    W[0] = 0.0
    assert np.allclose(Exp_batch(W), np.array([Exp(w) for w in W]))
