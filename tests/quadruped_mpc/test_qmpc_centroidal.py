"""The centroidal model (1): Jacobians vs finite differences, batch vs single, MuJoCo dynamics."""

import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from cabletow.math.so3 import euler_zyx_to_quat, euler_zyx_to_rot, quat_to_euler_zyx
from cabletow.models import a1
from cabletow.quadruped.centroidal import (
    CentroidalModel,
    CentroidalParams,
    base_from_state,
    linearise_horizon,
)



@pytest.fixture(scope="module")
def model() -> CentroidalModel:
    return CentroidalModel()


def _random_xu(seed: int):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(0, 0.2, 3), rng.normal(0, 1, 3), rng.normal(0, 1, 3),
                        rng.normal(0, 1, 3), a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.2, 12)])
    u = np.concatenate([rng.normal(0, 30, 12), rng.normal(0, 2, 12)])
    return x, u, rng.normal(size=3), rng.normal(size=3)


def _fd(fun, z, eps=1e-6):
    cols = []
    for i in range(z.size):
        e = np.zeros(z.size)
        e[i] = eps
        cols.append((fun(z + e) - fun(z - e)) / (2 * eps))
    return np.array(cols).T


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("transport", [False, True])
def test_dynamics_jacobians_match_finite_differences(seed, transport):
    m = CentroidalModel(CentroidalParams(include_transport_term=transport))
    x, u, t1, t2 = _random_xu(seed)
    a, b = m.jacobians(x, u)
    np.testing.assert_allclose(a, _fd(lambda z: m.f(z, u, t1, t2), x), atol=1e-6)
    np.testing.assert_allclose(b, _fd(lambda z: m.f(x, z, t1, t2), u), atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_foot_velocity_jacobians_match_finite_differences(model, seed):
    x, u, _, _ = _random_xu(seed)
    gx, gu = model.foot_velocity_jacobians(x, u)
    fx = _fd(lambda z: model.foot_velocity_world(z, u).ravel(), x)
    fu = _fd(lambda z: model.foot_velocity_world(x, z).ravel(), u)
    np.testing.assert_allclose(gu.reshape(12, 24), fu, atol=1e-6)
    np.testing.assert_allclose(gx.reshape(12, 24)[:, :12], fx[:, :12], atol=1e-6)
    # the q-columns drop only the d(J v^j)/dq term: exact when v^j = 0
    u0 = u.copy()
    u0[12:] = 0.0
    gx0, _ = model.foot_velocity_jacobians(x, u0)
    fx0 = _fd(lambda z: model.foot_velocity_world(z, u0).ravel(), x)
    np.testing.assert_allclose(gx0.reshape(12, 24), fx0, atol=1e-6)


def test_kinematics_jacobian_and_foot_positions(model):
    x, _, _, _ = _random_xu(3)
    kin = model.kinematics(x[12:])
    fd = _fd(lambda q: model.kinematics(q).r.ravel(), x[12:])
    np.testing.assert_allclose(kin.dr_dq.reshape(12, 12), fd, atol=1e-6)
    # foot positions = p + R r_i; stand posture feet under the hips at ~0.28 m below the base
    k0 = model.kinematics(a1.STAND_JOINT_POSITIONS_RAD)
    feet_b = k0.r + k0.com_b
    assert np.all(np.abs(feet_b[:, 2] + 0.279) < 0.01)
    assert np.all(np.sign(feet_b[:, 0]) == [1, 1, -1, -1]) and np.all(np.sign(feet_b[:, 1]) == [-1, 1, -1, 1])


def test_batch_linearisation_equals_single(model):
    xs, us, kins = [], [], []
    for s in range(3):
        x, u, t1, t2 = _random_xu(10 + s)
        xs.append(x)
        us.append(u)
        kins.append(model.kinematics(x[12:]))
    xs, us = np.array(xs), np.array(us)
    lin = linearise_horizon(model, xs, us, t1, t2, kins)
    for k in range(3):
        a, b = model.jacobians(xs[k], us[k])
        gx, gu = model.foot_velocity_jacobians(xs[k], us[k])
        np.testing.assert_allclose(lin.f[k], model.f(xs[k], us[k], t1, t2), atol=1e-12)
        np.testing.assert_allclose(lin.a[k], a, atol=1e-12)
        np.testing.assert_allclose(lin.b[k], b, atol=1e-12)
        np.testing.assert_allclose(lin.gx[k], gx, atol=1e-12)
        np.testing.assert_allclose(lin.gu[k], gu, atol=1e-12)
        np.testing.assert_allclose(lin.foot_vel[k], model.foot_velocity_world(xs[k], us[k]), atol=1e-12)
        np.testing.assert_allclose(lin.foot_pos[k], model.foot_positions_world(xs[k]), atol=1e-12)


def test_euler_quaternion_round_trip():
    rng = np.random.default_rng(4)
    for _ in range(20):
        th = rng.uniform([-1, -1.2, -3], [1, 1.2, 3])
        qt = euler_zyx_to_quat(th)
        np.testing.assert_allclose(quat_to_euler_zyx(qt), th, atol=1e-10)
        # quaternion rotation equals R(theta)
        w, x, y, z = qt
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(r, euler_zyx_to_rot(th), atol=1e-12)


def test_state_from_base_round_trip(model, stand_base):
    rng = np.random.default_rng(5)
    th = np.array([0.1, -0.05, 0.7])
    base = stand_base(1.0, quat_wxyz=euler_zyx_to_quat(th), p_world=np.array([1.0, 2.0, 0.3]),
                      v_world=rng.normal(size=3), omega_body=rng.normal(size=3),
                      q=a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.1, 12), dq=rng.normal(size=12))
    x = model.state_from_base(base)
    back = base_from_state(model, x, base.dq, base.t)
    for name in ("p_world", "v_world", "omega_body", "q"):
        np.testing.assert_allclose(getattr(back, name), getattr(base, name), atol=1e-10)
    np.testing.assert_allclose(x[:3], th, atol=1e-10)
    # CoM velocity by finite difference of the CoM position along the base motion
    eps = 1e-6
    rot = euler_zyx_to_rot(th)
    def com(s):
        q = base.q + s * base.dq
        th_s = th  # attitude change handled by the omega x c term below
        return base.p_world + s * base.v_world + euler_zyx_to_rot(th_s) @ model.kinematics(q).com_b
    v_fd = (com(eps) - com(-eps)) / (2 * eps) + rot @ np.cross(base.omega_body, model.kinematics(base.q).com_b)
    np.testing.assert_allclose(rot @ x[9:12], v_fd, atol=1e-6)


# --------------------------------------------------------------------------- MuJoCo
def _mujoco_locked_model(q: np.ndarray, tmp: pathlib.Path) -> mujoco.MjModel:
    """MuJoCo model of the same URDF (visual/collision meshes stripped), joints locked at q
    (bodies rotated by the joint angle, joints deleted), a free joint on the base."""
    tree = ET.parse(a1.urdf_path())
    root = tree.getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    path = tmp / "a1_nomesh.urdf"
    tree.write(path)
    spec = mujoco.MjSpec.from_file(str(path))
    for j, name in enumerate(a1.JOINT_NAMES):
        jt = spec.joint(name)
        body = jt.parent
        assert np.allclose(jt.pos, 0.0)
        qa = np.zeros(4)
        mujoco.mju_axisAngle2Quat(qa, np.asarray(jt.axis, dtype=float), float(q[j]))
        newq = np.zeros(4)
        mujoco.mju_mulQuat(newq, np.asarray(body.quat, dtype=float), qa)
        body.quat = newq
        spec.delete(jt)
    spec.worldbody.first_body().add_freejoint()
    return spec.compile()


@pytest.mark.parametrize("seed", [0, 1])
def test_dynamics_match_mujoco_rigid_body(model, tmp_path, seed):
    """With the joints locked at the nominal posture (q_dot = 0, the state's v = 0), the
    A1 is one rigid body: MuJoCo's base angular acceleration must equal (1c) and its CoM
    acceleration (rotated into the body frame) must equal (1d), for the same foot forces."""
    rng = np.random.default_rng(seed)
    q = a1.STAND_JOINT_POSITIONS_RAD
    mjm = _mujoco_locked_model(q, tmp_path)
    assert abs(mjm.body_subtreemass[1] - model.mass_kg) < 1e-9
    d = mujoco.MjData(mjm)
    th = rng.uniform(-0.3, 0.3, 3)
    omega = rng.normal(0, 1.0, 3)
    p_base = np.array([0.2, -0.1, 0.4])
    d.qpos[:3] = p_base
    d.qpos[3:7] = euler_zyx_to_quat(th)
    d.qvel[3:6] = omega  # MuJoCo free joint: angular velocity in the body frame
    mujoco.mj_forward(mjm, d)
    kin = model.kinematics(q)
    rot = euler_zyx_to_rot(th)
    com_w = p_base + rot @ kin.com_b
    # the CoM velocity is omega x c, set the linear dofs so that v (CoM, body) = 0
    d.qvel[:3] = -rot @ np.cross(omega, kin.com_b)
    forces_b = rng.normal([0, 0, 34], [10, 10, 10], (4, 3))
    for i in range(4):
        pt = com_w + rot @ kin.r[i]
        mujoco.mj_applyFT(mjm, d, rot @ forces_b[i], np.zeros(3), pt, 1, d.qfrc_applied)
    mujoco.mj_forward(mjm, d)
    alpha_b = d.qacc[3:6]
    x = np.concatenate([th, com_w, omega, np.zeros(3), q])
    u = np.concatenate([forces_b.ravel(), np.zeros(12)])
    xdot = model.f(x, u, np.zeros(3), np.zeros(3), kin)
    np.testing.assert_allclose(xdot[6:9], alpha_b, rtol=1e-6, atol=1e-6)  # (1c)
    # CoM acceleration from the body origin's: a_o + alpha x r + w x (w x r), world
    r_w = rot @ kin.com_b
    w_w = rot @ omega
    a_com = d.qacc[:3] + np.cross(rot @ alpha_b, r_w) + np.cross(w_w, np.cross(w_w, r_w))
    np.testing.assert_allclose(xdot[9:12], rot.T @ a_com, rtol=1e-6, atol=1e-6)  # (1d), v = 0
    # and the centroidal inertia from pinocchio equals MuJoCo's inertia of the locked body
    mj_i = np.zeros(9)
    mujoco.mju_quat2Mat(mj_i, mjm.body_iquat[1])
    ri = mj_i.reshape(3, 3)
    np.testing.assert_allclose(ri @ np.diag(mjm.body_inertia[1]) @ ri.T, model.inertia_body, atol=1e-6)
