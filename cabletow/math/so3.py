"""Rotations, the one home of each conversion: hat/vee, Exp/Log, right Jacobian, quaternions,
Z-Y-X Euler angles and rotation matrices.

Conventions: rotation matrices map body vectors into the world frame (R @ v_body = v_world);
quaternions are (w, x, y, z), unit, same rotation; Euler angles are Z-Y-X,
theta = (roll, pitch, yaw) [rad] with R = Rz(yaw) Ry(pitch) Rx(roll) (the paper's theta in (1a)). ``Exp``/``Log`` are the exponential map
and its inverse between so(3) ~ R^3 (rotation vectors [rad]) and SO(3) (Lu, Xu, Zhang 2022,
on-manifold MPC; the paper's Exp/Log in (3d), (4c)). All functions are pure and accept
float64 numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

SMALL_ANGLE_RAD = 1e-6
"""Below this rotation angle [rad] Taylor expansions replace the closed forms."""
NEAR_PI_RAD = 1e-3
"""Within this distance of pi [rad] Log uses the symmetric-part formula."""


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix [w]x with [w]x v = w x v. ``w``: (3,)."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(W: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` (uses the antisymmetric part of ``W``)."""
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def Exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` [rad] (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    th2 = float(w @ w)
    th = np.sqrt(th2)
    W = hat(w)
    if th < SMALL_ANGLE_RAD:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
    return np.eye(3) + a * W + b * (W @ W)


def Log(R: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of the rotation matrix ``R``, angle in [0, pi]; robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    c = 0.5 * (np.trace(R) - 1.0)
    c = min(1.0, max(-1.0, c))
    # atan2 of (sin, cos) is well conditioned at both ends, unlike arccos(c) near +-1
    th = float(np.arctan2(np.linalg.norm(vee(R)), c))
    if th < SMALL_ANGLE_RAD:
        # R ~ I + [w]x: first-order with the second-order correction of sin(th)/th.
        return vee(R) * (1.0 + th * th / 6.0)
    if np.pi - th < NEAR_PI_RAD:
        # R = I + 2 n n^T - ... near pi: recover the axis from the symmetric part
        # (R + R^T)/2 = cos(th) I + (1 - cos(th)) n n^T, sign from the antisymmetric part.
        S = 0.5 * (R + R.T) - c * np.eye(3)
        S /= 1.0 - c
        k = int(np.argmax(np.diag(S)))
        n = S[:, k] / np.sqrt(max(S[k, k], 1e-300))
        n /= np.linalg.norm(n)
        v = vee(R)  # = sin(th) n
        if float(n @ v) < 0.0:
            n = -n
        return th * n
    return vee(R) * (th / np.sin(th))


def right_jacobian(w: np.ndarray) -> np.ndarray:
    """Right Jacobian J_r(w) of SO(3): Exp(w + dw) ~ Exp(w) Exp(J_r(w) dw)."""
    w = np.asarray(w, dtype=float)
    th2 = float(w @ w)
    th = np.sqrt(th2)
    W = hat(w)
    if th < SMALL_ANGLE_RAD:
        return np.eye(3) - 0.5 * W + (W @ W) / 6.0
    return (
        np.eye(3)
        - (1.0 - np.cos(th)) / th2 * W
        + (th - np.sin(th)) / (th2 * th) * (W @ W)
    )


def unit_vector(v: np.ndarray) -> np.ndarray:
    """``v / np.linalg.norm(v)`` of a 1-D float array, bit for bit (the same dot and sqrt)
    without norm's per-call overhead (this runs at 500 Hz in several places)."""
    return v / math.sqrt(float(v.dot(v)))


def quat_to_rot(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); the quaternion is normalised first."""
    w, x, y, z = unit_vector(np.asarray(q_wxyz, dtype=float).ravel()).tolist()
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    diag = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(diag))
    if k == 0:
        s = 2.0 * np.sqrt(max(1.0 + tr, 1e-300))
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = 2.0 * np.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 1e-300))
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = 2.0 * np.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 1e-300))
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 1e-300))
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to ``M`` (SVD), for re-orthonormalising integrated attitudes."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    """Rotation about world z by ``yaw_rad`` [rad]."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (the same rotation); identity if |q| is ~0 or non-finite."""
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = q / n
    return -q if q[0] < 0.0 else q


def euler_zyx_to_rot(theta: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) of theta = (roll, pitch, yaw) [rad]."""
    th = np.asarray(theta, dtype=float)
    cr, cp, cy = np.cos(th).tolist()
    sr, sp, sy = np.sin(th).tolist()
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rot_to_euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a rotation matrix, pitch in [-pi/2, pi/2]."""
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def quat_to_euler_zyx(q_wxyz: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def euler_zyx_to_quat(theta: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of Z-Y-X Euler angles theta = (roll, pitch, yaw) [rad]."""
    cr, sr = np.cos(theta[0] / 2), np.sin(theta[0] / 2)
    cp, sp = np.cos(theta[1] / 2), np.sin(theta[1] / 2)
    cy, sy = np.cos(theta[2] / 2), np.sin(theta[2] / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def tilt_rad(quats: np.ndarray) -> np.ndarray:
    """Angle between body z and world z [rad] of (N, 4) quaternions (w, x, y, z), normalised
    here (NaN for a zero quaternion)."""
    q = np.asarray(quats, dtype=float).reshape(-1, 4)
    nrm = np.sum(q * q, axis=1)
    r22 = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2) / np.where(nrm > 0, nrm, np.nan)
    return np.arccos(np.clip(r22, -1.0, 1.0))


def roll_pitch_rad(quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-Y-X roll and pitch [rad] of (N, 4) quaternions (w, x, y, z), normalised here."""
    q = np.asarray(quats, dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def Exp_batch(w: np.ndarray) -> np.ndarray:
    """:func:`Exp` of each row of ``w`` (n, 3) -> (n, 3, 3)."""
    w = np.asarray(w, dtype=float).reshape(-1, 3)
    th2 = np.einsum("ij,ij->i", w, w)
    th = np.sqrt(th2)
    small = th < SMALL_ANGLE_RAD
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    W = np.zeros((w.shape[0], 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return np.eye(3) + a[:, None, None] * W + b[:, None, None] * (W @ W)
