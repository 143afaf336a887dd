"""QuadrupedEstimator: static convergence, constant-velocity tracking, odometry, contacts."""

import dataclasses

import numpy as np

from cabletow.models import a1
from cabletow.quadruped.estimator import EstimatorParams, QuadrupedEstimator
from cabletow.quadruped.kinematics import A1Kinematics
from cabletow.types import LowState

G = 9.81
DT = 0.002
KIN = A1Kinematics()
R_STAND, _ = KIN.feet_in_body(a1.STAND_JOINT_POSITIONS_RAD)
Z_STAND = a1.FOOT_RADIUS_M - R_STAND[:, 2].mean()  # base height with feet on the ground


def _ik(feet_body, q0):
    """Joint angles putting the feet at ``feet_body`` (4, 3) (Newton per leg)."""
    q = q0.copy()
    for _ in range(20):
        pos, jac = KIN.feet_in_body(q)
        err = feet_body - pos
        if np.abs(err).max() < 1e-10:
            break
        for leg in range(4):
            q[3 * leg:3 * leg + 3] += np.linalg.solve(jac[leg], err[leg])
    return q


def _static(t, force=35.0, q=None, accel_noise=None):
    acc = np.array([0, 0, G]) if accel_noise is None else np.array([0, 0, G]) + accel_noise
    return LowState(t=t, imu_accel=acc, q=a1.STAND_JOINT_POSITIONS_RAD.copy() if q is None else q,
                    foot_force=np.full(4, force) if np.isscalar(force) else force)


def test_static_robot_converges():
    dut = QuadrupedEstimator()
    rng = np.random.default_rng(0)
    for k in range(1000):
        est = dut.update_low_state(_static(k * DT, accel_noise=rng.normal(0, 0.2, 3)))
    assert est.contact.all()
    assert np.linalg.norm(est.v_world) < 0.01
    assert abs(est.p_world[2] - Z_STAND) < 0.005
    assert np.linalg.norm(est.p_world[0:2]) < 0.01


def test_constant_velocity_tracked():
    rng = np.random.default_rng(1)
    speed = np.array([0.25, -0.1, 0.0])
    feet_world0 = R_STAND + np.array([0.06, -0.02, 0.0]) + np.array([0, 0, Z_STAND])
    dut = QuadrupedEstimator(EstimatorParams(initial_xy_std_m=0.01))
    q_prev = _ik(feet_world0 - np.array([0, 0, Z_STAND]), a1.STAND_JOINT_POSITIONS_RAD)
    errs = []
    for k in range(250):
        t = k * DT
        p = np.array([0.0, 0.0, Z_STAND]) + speed * t
        q = _ik(feet_world0 - p, q_prev)
        dq = (q - q_prev) / DT if k else -np.zeros(12)
        q_prev = q
        ls = LowState(t=t, imu_accel=np.array([0, 0, G]) + rng.normal(0, 0.3, 3),
                      imu_gyro=rng.normal(0, 0.005, 3), q=q + rng.normal(0, 0.002, 12),
                      dq=dq + rng.normal(0, 0.05, 12), foot_force=np.full(4, 35.0))
        est = dut.update_low_state(ls)
        errs.append(np.linalg.norm(est.v_world - speed))
    assert k > 0 and est.contact.all()
    assert np.mean(errs[100:]) < 0.03
    assert np.linalg.norm(est.p_world - p) < 0.02


def _creeping_walk(params, creep, seconds=8.0, speed=(0.005, 0.0, 0.0)):
    """All four feet in stance sliding at ``creep`` [m/s] (world) while the base moves at
    ``speed``; lidar odometry of the true position at 10 Hz. Returns (v error, p error) of
    the estimate averaged over the last 2 s."""
    rng = np.random.default_rng(3)
    speed, creep = np.asarray(speed), np.asarray(creep)
    feet0 = R_STAND + np.array([0, 0, Z_STAND])
    dut = QuadrupedEstimator(params)
    q_prev = _ik(R_STAND, a1.STAND_JOINT_POSITIONS_RAD)
    dv, dp = [], []
    n = int(seconds / DT)
    for k in range(n):
        t = k * DT
        p = np.array([0.0, 0.0, Z_STAND]) + speed * t
        q = _ik(feet0 + creep * t - p, q_prev)
        dq = (q - q_prev) / DT if k else np.zeros(12)
        q_prev = q
        ls = LowState(t=t, imu_accel=np.array([0, 0, G]) + rng.normal(0, 0.3, 3),
                      imu_gyro=rng.normal(0, 0.005, 3), q=q + rng.normal(0, 0.001, 12),
                      dq=dq + rng.normal(0, 0.05, 12), foot_force=np.full(4, 35.0))
        est = dut.update_low_state(ls)
        if k % 50 == 0:
            dut.update_odometry(t, p + rng.normal(0, 0.01, 3))
        if t >= seconds - 2.0:
            dv.append(est.v_world - speed)
            dp.append(est.p_world - p)
    return np.mean(dv, axis=0), np.mean(dp, axis=0)


def test_creeping_feet_do_not_bias_the_velocity():
    """Stance feet that creep (a rolling-model error: their contact point is not at rest)
    make the leg-odometry velocity read low by the creep; the creep state c, pinned by the
    lidar odometry, takes it up. The same walk with c frozen keeps the bias."""
    creep = np.array([0.01, 0.0, 0.0])   # 10 mm/s, like the sim's towing gait's bias
    plain = dict(rolling_radius_m=0.0, initial_xy_std_m=0.01)
    dv, dp = _creeping_walk(EstimatorParams(**plain), creep)
    dv_frozen, dp_frozen = _creeping_walk(EstimatorParams(creep_std_m_s=1e-9, **plain), creep)
    assert dv_frozen[0] < -0.006          # the test must be able to fail: the bias is there
    assert abs(dv[0]) < 0.002 and abs(dp[0]) < 0.003
    assert abs(dp_frozen[0]) > 2 * abs(dp[0])


def test_odometry_pulls_drifted_position_back():
    # the estimate starts 0.3 m off (as after slipping feet) and is confident about it
    dut = QuadrupedEstimator(EstimatorParams(initial_xy_m=(0.3, -0.2), initial_xy_std_m=0.01))
    truth = np.array([0.0, 0.0, Z_STAND])
    for k in range(200):
        est = dut.update_low_state(_static(k * DT))
    drift = np.linalg.norm(est.p_world[0:2] - truth[0:2])
    assert drift > 0.3  # the test must be able to fail: there is drift to correct
    # lidar odometry at 10 Hz, each pose 40 ms old (applied on arrival)
    for k in range(200, 2200):
        dut.update_low_state(_static(k * DT))
        if k == 700:
            half_way = np.linalg.norm(dut.estimate.p_world - truth)
        if k % 50 == 0:
            assert dut.update_odometry(k * DT - 0.04, truth, np.array([1.0, 0, 0, 0]))
    est = dut.estimate
    final = np.linalg.norm(est.p_world - truth)
    assert final < half_way < 0.5 * drift
    assert final < 0.1 * drift
    assert np.linalg.norm(est.v_world) < 0.05
    assert not dut.update_odometry(4.5, np.array([np.nan, 0, 0]))


def test_false_contact_spike_rejected_and_touchdown_detected():
    dut = QuadrupedEstimator()
    t = 0.0
    for _ in range(100):
        est = dut.update_low_state(_static(t)); t += DT
    assert est.contact.all()
    # FR lifts off: force drops, the foot goes up 8 cm (three feet hold the robot)
    forces = np.array([0.0, 45.0, 45.0, 45.0])
    feet = R_STAND.copy()
    feet[0, 2] += 0.10
    q_swing = _ik(feet, a1.STAND_JOINT_POSITIONS_RAD)
    for _ in range(10):
        est = dut.update_low_state(_static(t, forces, q_swing)); t += DT
    assert not est.contact[0] and est.contact[1:].all()
    # a one-sample spike of the swinging foot's sensor
    spike = forces.copy(); spike[0] = 150.0
    est = dut.update_low_state(_static(t, spike, q_swing)); t += DT
    assert not est.contact[0]
    # a sustained spike while the foot is high (height guard)
    for _ in range(10):
        est = dut.update_low_state(_static(t, spike, q_swing)); t += DT
        assert not est.contact[0]
    # real touchdown: the foot back on the ground with force, detected within 2 samples
    for n in range(3):
        est = dut.update_low_state(_static(t, 35.0)); t += DT
    assert est.contact.all()


def test_non_finite_sample_rejected():
    dut = QuadrupedEstimator()
    good = dut.update_low_state(_static(0.0))
    bad = LowState(t=DT, imu_accel=np.array([np.nan, 0, G]), q=a1.STAND_JOINT_POSITIONS_RAD,
                   foot_force=np.full(4, 35.0))
    est = dut.update_low_state(bad)
    assert not dut.last_ok and dut.n_rejected == 1 and est is good
    assert np.all(np.isfinite(dut.update_low_state(_static(2 * DT)).p_world)) and dut.last_ok


def test_feet_in_body_motion_matches_the_jacobians():
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.3, 12)
        dq, omega = rng.normal(0, 5, 12), rng.normal(0, 1, 3)
        pos, jac = KIN.feet_in_body(q)
        p2, vel = KIN.feet_in_body_motion(q.tolist(), dq.tolist(), omega.tolist())
        np.testing.assert_allclose(p2, pos, rtol=0, atol=1e-15)
        ref = np.cross(omega, pos) + np.einsum("lij,lj->li", jac, dq.reshape(4, 3))
        np.testing.assert_allclose(vel, ref, rtol=0, atol=1e-13)


def test_feet_in_body_motion_of_a_point_below_the_foot_is_its_finite_difference():
    """The velocity of a point fixed to the calf at an offset from the foot frame (the
    rolling contact point) against a central difference of its position, trunk still."""
    import pinocchio as pin

    model, data = KIN.model, KIN.model.createData()
    rng = np.random.default_rng(8)
    offset = np.array([0.003, -0.002, -0.0077])
    h = 1e-6
    for _ in range(10):
        q = a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.3, 12)
        dq = rng.normal(0, 5, 12)
        _, vel, rel = KIN.feet_in_body_motion(q.tolist(), dq.tolist(), [0.0, 0.0, 0.0], offset.tolist())
        _, centre = KIN.feet_in_body_motion(q.tolist(), dq.tolist(), [0.0, 0.0, 0.0])
        np.testing.assert_allclose(np.subtract(vel, centre), rel, rtol=0, atol=1e-15)

        def points(qj):
            qp = pin.neutral(model)
            qp[7:] = a1.unitree_to_pin(qj)
            pin.framesForwardKinematics(model, data, qp)
            return np.array([data.oMf[f].translation + data.oMf[f].rotation @ rot0[i].T @ offset
                             for i, f in enumerate(KIN.foot_ids)])

        qp0 = pin.neutral(model)
        qp0[7:] = a1.unitree_to_pin(q)
        pin.framesForwardKinematics(model, data, qp0)
        rot0 = [data.oMf[f].rotation.copy() for f in KIN.foot_ids]
        fd = (points(q + h * dq) - points(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(vel, fd, rtol=0, atol=1e-6)


def _quat(roll, pitch, yaw):
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def test_update_equals_the_dense_28_row_filter():
    """The fused 19-row Cholesky update is the module docstring's 28-row KF (12 kinematic,
    12 stance-velocity, 4 height rows, K = P H^T S^-1), up to rounding, on a trot-like
    sequence: two diagonal feet in swing, rotating trunk, moving joints. A foot's velocity
    rows carry x touchdown_inflation for its first touchdown_settle_samples in contact. The
    stance feet creep at c (state 18..20, Gauss-Markov), which the velocity rows see as -c."""
    from cabletow.math.so3 import quat_to_rot

    p = EstimatorParams(rolling_radius_m=0.0)   # the foot centre at rest, as written below
    dut = QuadrupedEstimator(p)
    rng = np.random.default_rng(6)
    q0 = a1.STAND_JOINT_POSITIONS_RAD
    n_x = 21
    h = np.zeros((28, n_x))
    for i in range(4):
        h[3 * i:3 * i + 3, 0:3] = -np.eye(3)
        h[3 * i:3 * i + 3, 6 + 3 * i:9 + 3 * i] = np.eye(3)
        h[12 + 3 * i:15 + 3 * i, 3:6] = np.eye(3)
        h[12 + 3 * i:15 + 3 * i, 18:21] = -np.eye(3)
        h[24 + i, 8 + 3 * i] = 1.0
    n_checked = 0
    stance_samples = np.zeros(4, int)
    n_settling = 0
    for k in range(300):
        t = k * DT
        swing = np.array([1, 0, 0, 1], bool) if (k // 60) % 2 else np.array([0, 1, 1, 0], bool)
        q = q0 + rng.normal(0, 0.05, 12)
        ls = LowState(t=t, imu_quat_wxyz=_quat(0.05 * np.sin(5 * t), 0.03, 0.2 * t),
                      imu_gyro=rng.normal(0, 0.3, 3), imu_accel=np.array([0, 0, G]) + rng.normal(0, 0.5, 3),
                      q=q, dq=rng.normal(0, 2, 12), foot_force=np.where(swing, 2.0, 60.0))
        x0, p0, c0, ground = dut.x.copy(), dut.P.copy(), dut.contact.copy(), dut.ground_z_m
        dut.update_low_state(ls)
        stance_samples = np.where(dut.contact, stance_samples + 1, 0)
        if k == 0 or not np.array_equal(c0, dut.contact):
            continue  # (a contact change is the hysteresis' business, not the update's)
        c = dut.contact
        rot = quat_to_rot(ls.imu_quat_wxyz)
        r_body, jac = KIN.feet_in_body(q)
        a = rot @ ls.imu_accel + np.array([0, 0, -G])
        x = x0.copy()
        x[0:3] += x0[3:6] * DT + 0.5 * a * DT * DT
        x[3:6] += a * DT
        decay = np.exp(-DT / p.creep_time_constant_s)
        for i in np.flatnonzero(c):   # the stance feet creep at c
            x[6 + 3 * i:9 + 3 * i] += x0[18:21] * DT
        x[18:21] *= decay
        f = np.eye(n_x)
        f[0:3, 3:6] = DT * np.eye(3)
        for i in np.flatnonzero(c):
            f[6 + 3 * i:9 + 3 * i, 18:21] = DT * np.eye(3)
        f[18:21, 18:21] = decay * np.eye(3)
        qrate = np.r_[np.full(3, p.pos_process_std_m_sqrt_s**2), np.full(3, p.accel_noise_std_m_s2**2),
                      np.repeat(np.where(c, p.foot_stance_std_m_sqrt_s, p.foot_swing_std_m_sqrt_s)**2, 3),
                      np.full(3, 2.0 * p.creep_std_m_s**2 / p.creep_time_constant_s)]
        pm = f @ p0 @ f.T + np.diag(qrate * DT)
        infl = np.where(c, 1.0, p.swing_inflation)
        settling = c & (stance_samples <= p.touchdown_settle_samples)
        n_settling += bool(settling.any())
        vel_infl = np.where(settling, p.touchdown_inflation, infl)
        r = np.r_[np.full(12, p.kin_pos_std_m**2), np.repeat(vel_infl * p.kin_vel_std_m_s**2, 3),
                  infl * p.foot_height_std_m**2]
        v_rel = np.cross(ls.imu_gyro, r_body) + np.einsum("lij,lj->li", jac, ls.dq.reshape(4, 3))
        z = np.r_[(r_body @ rot.T).ravel(), (-(v_rel @ rot.T)).ravel(),
                  np.full(4, ground + a1.FOOT_RADIUS_M)]
        s = h @ pm @ h.T + np.diag(r)
        gain = np.linalg.solve(s, h @ pm).T
        x_ref = x + gain @ (z - h @ x)
        p_ref = pm - gain @ h @ pm
        np.testing.assert_allclose(dut.x, x_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dut.P, p_ref, rtol=0, atol=1e-13)
        n_checked += 1
    assert n_checked > 250 and 0 < dut.contact.sum() < 4 and n_settling > 20


def test_an_odometry_fix_keeps_the_rest_of_the_estimate():
    """update_odometry moves p and v; every other field stays (it used to rebuild the
    estimate field by field, which dropped the feet's forces added since)."""
    dut = QuadrupedEstimator()
    for k in range(50):
        dut.update_low_state(_static(k * DT))
    # the feet's forces, as the estimator node adds them (non-zero, so that losing them shows)
    dut._last = dataclasses.replace(dut.estimate, foot_force_world=np.arange(12.0).reshape(4, 3) + 1.0)
    before = dut.estimate
    assert dut.update_odometry(before.t, before.p_world + np.array([0.05, 0.0, 0.0]))
    after = dut.estimate
    assert after.p_world[0] > before.p_world[0]
    for name in ("t", "quat_wxyz", "omega_body", "q", "dq", "contact", "foot_force_world"):
        np.testing.assert_array_equal(getattr(after, name), getattr(before, name))
