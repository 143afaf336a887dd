"""Hand-checked frame conversions (ENU/FLU <-> NED/FRD)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cabletow import frames
from cabletow.math import so3

Q_ID = np.array([1.0, 0.0, 0.0, 0.0])


def same_rotation(a, b, tol=1e-9):
    return np.allclose(so3.quat_to_rot(a), so3.quat_to_rot(b), atol=tol)


def test_world_vectors_swap_xy_and_flip_z():
    assert np.allclose(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # east 1, north 2, up 3
    assert np.allclose(frames.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])


def test_body_vectors_flip_y_and_z():
    assert np.allclose(frames.flu_to_frd([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    assert np.allclose(frames.frd_to_flu([0.1, -0.2, -0.3]), [0.1, 0.2, 0.3])


def test_nose_north_is_yaw_zero_ned_and_yaw_90_enu():
    q_enu = frames.quat_ned_frd_to_enu_flu(Q_ID)
    assert same_rotation(q_enu, so3.euler_zyx_to_quat((0.0, 0.0, math.pi / 2)))
    assert math.isclose(so3.quat_to_euler_zyx(q_enu)[2], math.pi / 2, abs_tol=1e-12)


def test_nose_east_is_yaw_zero_enu_and_yaw_90_ned():
    q_ned = frames.quat_enu_flu_to_ned_frd(Q_ID)
    assert np.allclose(q_ned, [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])
    assert math.isclose(so3.quat_to_euler_zyx(q_ned)[2], math.pi / 2, abs_tol=1e-12)


def test_roll_right_in_frd_puts_the_right_side_down_in_enu():
    q_enu = frames.quat_ned_frd_to_enu_flu(so3.euler_zyx_to_quat((0.3, 0.0, 0.0)))
    right_flu = np.array([0.0, -1.0, 0.0])
    right_enu = so3.quat_to_rot(q_enu) @ right_flu
    assert math.isclose(right_enu[2], -math.sin(0.3), abs_tol=1e-12)  # right wing down
    assert math.isclose(right_enu[0], math.cos(0.3), abs_tol=1e-12)   # nose north => right is east
    roll, pitch, yaw = so3.quat_to_euler_zyx(q_enu)
    assert math.isclose(roll, 0.3, abs_tol=1e-12) and math.isclose(yaw, math.pi / 2, abs_tol=1e-12)


def test_pitch_up_in_frd_is_negative_pitch_in_flu():
    q_enu = frames.quat_ned_frd_to_enu_flu(so3.euler_zyx_to_quat((0.0, 0.2, 0.0)))
    nose_enu = so3.quat_to_rot(q_enu) @ np.array([1.0, 0.0, 0.0])
    assert math.isclose(nose_enu[2], math.sin(0.2), abs_tol=1e-12)  # nose up
    assert math.isclose(so3.quat_to_euler_zyx(q_enu)[1], -0.2, abs_tol=1e-12)


def test_yaw_rate_left_in_flu_is_negative_yaw_rate_in_frd():
    assert np.allclose(frames.flu_to_frd([0.0, 0.0, 0.5]), [0.0, 0.0, -0.5])


unit_quats = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=200, deadline=None)
@given(unit_quats, st.lists(st.floats(-10, 10, allow_nan=False), min_size=3, max_size=3))
def test_attitude_conversion_is_consistent_with_vector_conversions(q, v):
    q_enu = so3.quat_normalize(np.array(q))
    v_flu = np.array(v)
    q_ned = frames.quat_enu_flu_to_ned_frd(q_enu)
    lhs = so3.quat_to_rot(q_ned) @ frames.flu_to_frd(v_flu)
    rhs = frames.enu_to_ned(so3.quat_to_rot(q_enu) @ v_flu)
    assert np.allclose(lhs, rhs, atol=1e-9)
    assert same_rotation(frames.quat_ned_frd_to_enu_flu(q_ned), q_enu)
    assert q_ned[0] >= 0.0 and math.isclose(np.linalg.norm(q_ned), 1.0)


@settings(max_examples=100, deadline=None)
@given(unit_quats, unit_quats)
def test_quat_multiply_composes_rotations(a, b):
    qa, qb = so3.quat_normalize(np.array(a)), so3.quat_normalize(np.array(b))
    assert np.allclose(so3.quat_to_rot(so3.quat_multiply(qa, qb)),
                       so3.quat_to_rot(qa) @ so3.quat_to_rot(qb), atol=1e-9)


def test_euler_roundtrip():
    q = so3.euler_zyx_to_quat((0.1, -0.2, 2.5))
    assert np.allclose(so3.quat_to_euler_zyx(q), (0.1, -0.2, 2.5))


def test_degenerate_quaternion_normalizes_to_identity():
    assert np.allclose(so3.quat_normalize([0.0, 0.0, 0.0, 0.0]), Q_ID)
    assert np.allclose(so3.quat_normalize([float("nan"), 0, 0, 0]), Q_ID)
