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
    sinusoidal torque on top; it tumbles, up to 15 rad/s) with F_TRUE on the feet; the observer
    ``dut`` sees q, v at every sample k with not ``skip(k)`` and the joint torques held over
    the interval that ends there (as LOW_STATE reports the torque of the last physics step).
    Returns its errors (N, 4, 3) after ``settle`` samples."""
    model, data = kin.model, kin.model.createData()
    q = pin.neutral(model)
    q[7:] = a1.unitree_to_pin(a1.STAND_JOINT_POSITIONS_RAD)
    v = np.zeros(model.nv)
    v[0:3], v[3:6] = [0.3, 0.0, 0.05], [0.1, -0.2, 0.05]
    dut.update(0.0, q, v, np.zeros(12))   # the first sample only starts the momentum
    errors = []
    for k in range(1, n + 1):
        t = (k - 1) * DT
        q_joints, dq_joints = a1.pin_to_unitree(q[7:]), a1.pin_to_unitree(v[6:])
        tau_unitree = (30.0 * (a1.STAND_JOINT_POSITIONS_RAD - q_joints) - 1.0 * dq_joints
                       + 2.0 * np.sin(2 * np.pi * 2.0 * t + np.arange(12)))
        for _ in range(SUBSTEPS):   # torques held over the interval, like the A1's motors
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            gen_force = np.zeros(model.nv)
            gen_force[6:] = a1.unitree_to_pin(tau_unitree)
            for fid, f in zip(kin.foot_ids, F_TRUE):
                gen_force += _contact_jacobian(model, data, fid).T @ f
            a = pin.aba(model, data, q, v, gen_force)
            v = v + a * (DT / SUBSTEPS)
            q = pin.integrate(model, q, v * (DT / SUBSTEPS))
        if not skip(k):
            est = dut.update(k * DT, q, v, tau_unitree)
            if k > settle:
                errors.append(est - F_TRUE)
    return np.array(errors)


def test_recovers_the_feet_forces_of_a_moving_robot_from_its_torques():
    """The observer, fed only q, v and the joint torques, returns the feet's forces."""
    kin = A1Kinematics()
    errors = _errors(MomentumContactObserver(MomentumObserverParams(gain_1_s=800.0), kin), kin)
    # measured: max 0.10 N, RMS 0.036 N
    assert np.abs(errors).max() < 0.15
    assert np.sqrt((errors ** 2).mean()) < 0.05
    # no bias on the stance feet (measured 0.056 N). The joint-space residual mapped through
    # the sample's own Jacobian (the legs turn with the trunk) left 0.8 N in y; the foot-centre
    # Jacobian instead of the contact point's gives 0.3 N in z
    assert np.abs(errors[:, [0, 3]].mean(axis=0)).max() < 0.08
    # and what a swing foot gets is nothing (measured 0.019 N RMS; the known terms at the new
    # sample instead of their trapezoid over the interval: 0.18 N)
    assert np.sqrt((errors[:, 1:3] ** 2).mean()) < 0.03


def test_the_feet_forces_do_not_depend_on_the_bandwidth():
    """The forces are filtered, not the joint-space residual: the bandwidth K sets the lag of
    the forces only, so their mean over the stance does not move with it (a residual filtered
    in joint space and mapped through the latest Jacobian: 0.80 N at K = 800, 1.34 N at 400,
    0.57 N at 2000, in y)."""
    kin = A1Kinematics()
    means = [_errors(MomentumContactObserver(MomentumObserverParams(gain_1_s=k), kin), kin)
             [:, [0, 3]].mean(axis=0) for k in (400.0, 2000.0)]
    assert np.abs(means[0] - means[1]).max() < 0.005   # measured 0.0004 N


def test_late_samples_keep_the_forces_stable():
    """Samples 6 ms apart (two in three lost) for 0.4 s: K dt = 4.8, where an explicit Euler
    step of the filter (a = 1 - K dt = -3.8) blows up. The exact step stays a lag."""
    kin = A1Kinematics()
    dut = MomentumContactObserver(MomentumObserverParams(gain_1_s=800.0), kin)
    errors = _errors(dut, kin, skip=lambda k: 100 <= k < 300 and k % 3 != 0, settle=100)
    assert np.all(np.isfinite(errors))
    assert np.abs(errors).max() < 2.5                      # measured 1.5 N
    assert np.sqrt((errors[-50:] ** 2).mean()) < 0.08   # and back to normal after (0.044 N)


def test_first_sample_and_non_finite_input_give_no_garbage():
    dut = MomentumContactObserver()
    q = pin.neutral(dut.model)
    f0 = dut.update(0.0, q, np.zeros(dut.model.nv), np.zeros(12))
    assert np.all(f0 == 0.0)
    bad = np.zeros(12)
    bad[3] = np.nan
    f1 = dut.update(0.002, q, np.zeros(dut.model.nv), bad)
    assert np.all(np.isfinite(f1)) and np.all(f1 == f0)
