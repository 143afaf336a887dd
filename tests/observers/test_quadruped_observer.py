"""QuadrupedObserver (6b),(6c),(7b),(7c) on a rigid body integrated from (1c),(1d) here."""

import numpy as np
import pinocchio as pin
import pytest

from cabletow.models import a1
from cabletow.models.a1 import pinocchio_model as a1_model
from cabletow.quadruped.observer import QuadrupedObserver, QuadrupedObserverParams
from cabletow.types import BaseState

Q_STAND = a1.STAND_JOINT_POSITIONS_RAD


def _body_model():
    """Inertia about the CoM, CoM offset and feet relative to the CoM, body axes, at stand."""
    model = a1_model()
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = a1.unitree_to_pin(Q_STAND)
    pin.ccrba(model, data, q, np.zeros(model.nv))
    pin.framesForwardKinematics(model, data, q)
    com = data.com[0].copy()
    feet = np.array([data.oMf[model.getFrameId(f)].translation for f in a1.FOOT_FRAMES])
    return data.Ig.inertia.copy(), com, feet - com, pin.computeTotalMass(model)


def _simulate(params, tau1_fn, tau2_fn, t_end=2.0, dt=0.002, sub=10):
    inertia, com_b, r, mass = _body_model()
    dut = QuadrupedObserver(params)
    rot = np.eye(3)
    omega = np.zeros(3)
    v = np.zeros(3)          # CoM velocity, body axes
    # GRFs carrying the weight with zero moment about the CoM (so the body does not spin up)
    a = np.zeros((6, 12))
    for i in range(4):
        a[0:3, 3 * i:3 * i + 3] = np.eye(3)
        a[3:6, 3 * i:3 * i + 3] = pin.skew(r[i])
    forces = np.linalg.lstsq(a, np.array([0.5, -0.3, mass * 9.81, 0, 0, 0]), rcond=None)[0]
    forces = forces.reshape(4, 3)
    t = 0.0
    out = []
    h = dt / sub
    for k in range(int(round(t_end / dt)) + 1):
        quat = pin.Quaternion(rot)
        base = BaseState(t=t, quat_wxyz=np.array([quat.w, quat.x, quat.y, quat.z]),
                         p_world=np.zeros(3), v_world=rot @ (v - np.cross(omega, com_b)),
                         omega_body=omega.copy(), q=Q_STAND.copy(), dq=np.zeros(12),
                         contact=np.ones(4, bool))
        est = dut.step(base, forces)
        assert est.ok
        out.append((t, est, rot.copy()))
        for _ in range(sub):  # (1c), (1d), (1a) integrated finely
            tm = t + 0.5 * h
            w_dot = np.linalg.solve(inertia, -np.cross(omega, inertia @ omega)
                                    + np.cross(r, forces).sum(axis=0)) + tau1_fn(tm)
            v_dot = rot.T @ np.array([0, 0, -9.81]) + forces.sum(axis=0) / mass + tau2_fn(tm)
            omega = omega + h * w_dot
            v = v + h * v_dot
            rot = rot @ pin.exp3(omega * h)
            t += h
    return out, mass


def _steady_errors(out, tau1_fn, tau2_fn, t_from):
    e1 = max(np.linalg.norm(e.tau_1 - tau1_fn(t)) for t, e, _ in out if t >= t_from)
    e2 = max(np.linalg.norm(e.tau_2 - tau2_fn(t)) for t, e, _ in out if t >= t_from)
    return e1, e2


def test_constant_disturbance_converges_and_force_is_m_R_tau2():
    tau1 = lambda t: np.array([0.3, -0.2, 0.1])
    tau2 = lambda t: np.array([1.5, -0.5, 0.8])
    out, mass = _simulate(QuadrupedObserverParams(epsilon=0.05), tau1, tau2)
    e1, e2 = _steady_errors(out, tau1, tau2, 1.0)
    assert e1 < 0.02 * np.linalg.norm(tau1(0)) + 1e-3
    assert e2 < 0.02 * np.linalg.norm(tau2(0))
    t, est, rot = out[-1]
    assert np.allclose(est.force_world_n, mass * rot @ est.tau_2)
    assert np.linalg.norm(est.force_world_n - mass * rot @ tau2(t)) < 0.05 * mass * 1.8


@pytest.mark.parametrize("eps_big,eps_small", [(0.1, 0.02)])
def test_steady_error_shrinks_with_epsilon(eps_big, eps_small):
    """Proposition 1, (8b), (8c): a slowly varying tau leaves an error ~ epsilon."""
    tau1 = lambda t: np.array([0.3 * np.sin(2 * t), 0.0, 0.2 * np.cos(2 * t)])
    tau2 = lambda t: np.array([1.5 * np.sin(1.5 * t), 0.5, 0.8 * np.cos(2 * t)])
    errs = {}
    for eps in (eps_big, eps_small):
        out, _ = _simulate(QuadrupedObserverParams(epsilon=eps), tau1, tau2, t_end=2.5)
        errs[eps] = _steady_errors(out, tau1, tau2, 1.0)
    assert errs[eps_small][0] < 0.5 * errs[eps_big][0]
    assert errs[eps_small][1] < 0.5 * errs[eps_big][1]


def test_disabled_gives_zero():
    out, _ = _simulate(QuadrupedObserverParams(enabled=False), lambda t: np.ones(3),
                       lambda t: np.ones(3), t_end=0.3)
    for _, est, _ in out:
        assert not est.enabled
        assert np.all(est.tau_1 == 0) and np.all(est.tau_2 == 0) and np.all(est.force_world_n == 0)


def test_nan_input_is_flagged_and_held():
    dut = QuadrupedObserver()
    base = BaseState(t=0.0, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.zeros(3),
                     v_world=np.zeros(3), omega_body=np.zeros(3), q=Q_STAND.copy(),
                     dq=np.zeros(12), contact=np.ones(4, bool))
    forces = np.tile([0.0, 0.0, 30.0], (4, 1))
    assert dut.step(base, forces).ok
    bad = BaseState(**{**base.__dict__, "t": 0.002, "omega_body": np.array([np.nan, 0, 0])})
    est = dut.step(bad, forces)
    assert not est.ok and np.all(np.isfinite(est.tau_1)) and np.all(np.isfinite(est.force_world_n))
    bad_f = forces.copy()
    bad_f[0, 0] = np.inf
    assert not dut.step(BaseState(**{**base.__dict__, "t": 0.004}), bad_f).ok
    assert dut.step(BaseState(**{**base.__dict__, "t": 0.006}), forces).ok


def _random_base(rng, t=0.0):
    quat = rng.normal(size=4)
    return BaseState(t=t, quat_wxyz=quat / np.linalg.norm(quat), p_world=rng.normal(0, 1, 3),
                     v_world=rng.normal(0, 0.5, 3), omega_body=rng.normal(0, 1, 3),
                     q=Q_STAND + rng.normal(0, 0.3, 12), dq=rng.normal(0, 5, 12),
                     contact=np.ones(4, bool))


def test_nominal_model_matches_the_world_frame_evaluation():
    """The body-frame evaluation (trunk at the origin) equals (1c), (1d) built from pinocchio at
    the actual pose, rotated to body axes, up to rounding."""
    model = a1_model()
    data = model.createData()
    feet = [model.getFrameId(f) for f in a1.FOOT_FRAMES]
    dut = QuadrupedObserver()
    rng = np.random.default_rng(3)
    for _ in range(50):
        base = _random_base(rng)
        forces = rng.normal([0, 0, 30], 10, (4, 3))
        omega, v_body, f1, f2, rot = dut.nominal(base, forces)
        w, x, y, z = base.quat_wxyz
        q = np.r_[base.p_world, x, y, z, w, a1.unitree_to_pin(base.q)]
        v = np.r_[rot.T @ base.v_world, base.omega_body, a1.unitree_to_pin(base.dq)]
        pin.ccrba(model, data, q, v)
        pin.framesForwardKinematics(model, data, q)
        inertia = rot.T @ data.Ig.inertia @ rot
        r = np.array([rot.T @ (data.oMf[i].translation - data.com[0]) for i in feet])
        ref_f1 = np.linalg.solve(inertia, np.cross(r, forces).sum(axis=0)
                                 - np.cross(base.omega_body, inertia @ base.omega_body))
        ref_f2 = rot.T @ np.array([0, 0, -9.81]) + forces.sum(axis=0) / pin.computeTotalMass(model)
        np.testing.assert_allclose(f1, ref_f1, rtol=0, atol=1e-11 * (1 + np.abs(ref_f1).max()))
        np.testing.assert_allclose(f2, ref_f2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v_body, rot.T @ data.hg.linear / pin.computeTotalMass(model),
                                   rtol=0, atol=1e-13)
        np.testing.assert_array_equal(omega, base.omega_body)


def test_estimate_is_a_complete_frozen_dataclass():
    """step() builds the estimate without the dataclass __init__: every field is set."""
    import dataclasses

    from cabletow.quadruped.observer import QuadrupedObserverEstimate
    dut = QuadrupedObserver()
    est = dut.step(_random_base(np.random.default_rng(0)), np.tile([0.0, 0.0, 30.0], (4, 1)))
    assert set(vars(est)) == {f.name for f in dataclasses.fields(QuadrupedObserverEstimate)}
    copy = dataclasses.replace(est)
    assert all(np.array_equal(getattr(copy, f), getattr(est, f)) for f in vars(est))
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.ok = False
