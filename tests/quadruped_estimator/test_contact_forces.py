"""The generalized-momentum contact-force observer against pinocchio forward dynamics."""

import numpy as np
import pinocchio as pin

from cabletow.models import a1
from cabletow.quadruped.contact_forces import MomentumContactObserver, MomentumObserverParams
from cabletow.quadruped.kinematics import A1Kinematics

DT = 0.002
SUBSTEPS = 8
"""The simulation's steps per observer sample (its integration error stays out of the way)."""


def _contact_jacobian(model, data, fid):
    """Linear Jacobian of the point one foot radius below the foot frame (world axes)."""
    jac = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    d = np.array([0.0, 0.0, -a1.FOOT_RADIUS_M])
    return jac[:3] - pin.skew(d) @ jac[3:]


F_TRUE = np.array([[8.0, -2.0, 60.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 1.0, 55.0]])
"""Forces on the stance feet FR and RL; the others swing [N]."""


def _errors(dut, kin, skip=lambda k: False, n=400, settle=200):
    """Forward-simulate the A1 (floating, joints held near the stance by a PD law with a
    sinusoidal torque on top) with F_TRUE on the feet; the observer ``dut`` sees q, v and
    the joint torques of every sample k with not ``skip(k)``. Returns its errors (N, 4, 3)
    after ``settle`` samples."""
    model, data = kin.model, kin.model.createData()
    q = pin.neutral(model)
    q[7:] = a1.unitree_to_pin(a1.STAND_JOINT_POSITIONS_RAD)
    v = np.zeros(model.nv)
    v[0:3], v[3:6] = [0.3, 0.0, 0.05], [0.1, -0.2, 0.05]
    errors = []
    for k in range(n):
        t = k * DT
        q_joints, dq_joints = a1.pin_to_unitree(q[7:]), a1.pin_to_unitree(v[6:])
        tau_unitree = (30.0 * (a1.STAND_JOINT_POSITIONS_RAD - q_joints) - 1.0 * dq_joints
                       + 2.0 * np.sin(2 * np.pi * 2.0 * t + np.arange(12)))
        if not skip(k):
            est = dut.update(t, q, v, tau_unitree)
            if k > settle:
                errors.append(est - F_TRUE)
        for _ in range(SUBSTEPS):   # torques held over the sample, like the A1's motors
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            gen_force = np.zeros(model.nv)
            gen_force[6:] = a1.unitree_to_pin(tau_unitree)
            for fid, f in zip(kin.foot_ids, F_TRUE):
                gen_force += _contact_jacobian(model, data, fid).T @ f
            a = pin.aba(model, data, q, v, gen_force)
            v = v + a * (DT / SUBSTEPS)
            q = pin.integrate(model, q, v * (DT / SUBSTEPS))
    return np.array(errors)


def test_recovers_the_feet_forces_of_a_moving_robot_from_its_torques():
    """The observer, fed only q, v and the joint torques, returns the feet's forces."""
    kin = A1Kinematics()
    errors = _errors(MomentumContactObserver(MomentumObserverParams(gain_1_s=800.0), kin), kin)
    # what is left is the residual's lag (1/K) behind J^T f as the legs move
    assert np.abs(errors).max() < 1.5
    assert np.sqrt((errors ** 2).mean()) < 0.4
    # no bias on the stance feet (the foot-centre Jacobian instead of the contact point's
    # gives 0.3 N in z)
    assert np.abs(errors[:, [0, 3]].mean(axis=0)).max() < 0.15
    # and what a swing foot gets is nothing
    assert np.sqrt((errors[:, 1:3] ** 2).mean()) < 0.4


def test_late_samples_keep_the_residual_stable():
    """Samples 6 ms apart (two in three lost) for 0.4 s: K dt = 4.8, where an explicit Euler
    step of the residual (a = 1 - K dt = -3.8) blows up. The exact step stays a lag."""
    kin = A1Kinematics()
    dut = MomentumContactObserver(MomentumObserverParams(gain_1_s=800.0), kin)
    errors = _errors(dut, kin, skip=lambda k: 100 <= k < 300 and k % 3 != 0, settle=100)
    assert np.all(np.isfinite(errors))
    assert np.abs(errors).max() < 5.0
    assert np.sqrt((errors[-50:] ** 2).mean()) < 0.4   # and back to normal after


def test_first_sample_and_non_finite_input_give_no_garbage():
    dut = MomentumContactObserver()
    q = pin.neutral(dut.model)
    f0 = dut.update(0.0, q, np.zeros(dut.model.nv), np.zeros(12))
    assert np.all(f0 == 0.0)
    bad = np.zeros(12)
    bad[3] = np.nan
    f1 = dut.update(0.002, q, np.zeros(dut.model.nv), bad)
    assert np.all(np.isfinite(f1)) and np.all(f1 == f0)
