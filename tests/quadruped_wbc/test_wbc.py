"""WholeBodyController: reproduces feasible MPC forces, respects limits, fails safe."""

import dataclasses

import numpy as np
import pinocchio as pin

from cabletow.models import a1
from cabletow.quadruped.kinematics import A1Kinematics, configuration
from cabletow.quadruped.wbc import (SafeParams, WbcParams, WholeBodyController, damping_command,
                                    stand_command, standing_plan)
from cabletow.types import BaseState

KIN = A1Kinematics()
LIM = a1.MOTOR_TORQUE_LIMIT_NM


def _base(**kw):
    b = dict(t=0.0, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.array([0, 0, 0.3]),
             v_world=np.zeros(3), omega_body=np.zeros(3), q=a1.STAND_JOINT_POSITIONS_RAD.copy(),
             dq=np.zeros(12), contact=np.ones(4, bool))
    b.update(kw)
    return BaseState(**b)


def _feasible_plan(base, contact=np.ones(4, bool)):
    """Standing plan whose body-frame forces balance gravity with zero moment about the CoM."""
    plan = standing_plan(base, KIN, contact=contact)
    q, v = configuration(base)
    com, _ = KIN.com(q, np.zeros(18))
    rot = KIN.data.oMi[1].rotation.copy()
    KIN.update(q, np.zeros(18))
    r = KIN.foot_positions_world() - com
    idx = np.flatnonzero(contact)
    a = np.zeros((6, 3 * len(idx)))
    for j, i in enumerate(idx):
        a[0:3, 3 * j:3 * j + 3] = np.eye(3)
        a[3:6, 3 * j:3 * j + 3] = pin.skew(r[i])
    f = np.linalg.lstsq(a, np.array([0, 0, KIN.mass_kg * 9.81, 0, 0, 0]), rcond=None)[0]
    u = np.zeros(24)
    for j, i in enumerate(idx):
        u[3 * i:3 * i + 3] = rot.T @ f[3 * j:3 * j + 3]
    return dataclasses.replace(plan, u=np.tile(u, (plan.horizon, 1))), f.reshape(-1, 3)


def _finite_cmd(cmd):
    return all(np.all(np.isfinite(getattr(cmd, k))) for k in ("tau_ff", "q_des", "dq_des", "kp", "kd"))


def test_feasible_standing_forces_reproduced():
    base = _base()
    plan, f_world = _feasible_plan(base)
    dut = WholeBodyController()
    res = dut.step(0.0, base, plan)
    assert res.ok, res.status
    err = np.linalg.norm(res.contact_forces_world - f_world, axis=1)
    assert np.all(err < 0.03 * np.linalg.norm(f_world, axis=1))
    assert np.all(np.abs(res.command.tau_ff) <= LIM)
    assert _finite_cmd(res.command)
    # static: the generalised accelerations are ~zero
    assert np.abs(res.qdd[0:6]).max() < 0.05


def test_tilted_three_legged_plan_solved_within_limits():
    quat = pin.Quaternion(pin.exp3(np.array([0.05, -0.08, 0.3])))
    base = _base(quat_wxyz=np.array([quat.w, quat.x, quat.y, quat.z]),
                 v_world=np.array([0.2, 0.0, -0.05]), omega_body=np.array([0.3, -0.2, 0.1]),
                 dq=np.linspace(-0.5, 0.5, 12))
    contact = np.array([False, True, True, True])
    plan, _ = _feasible_plan(_base(), contact)
    # swing foot: 5 cm above where it is now, moving up
    fp = plan.foot_pos_world.copy()
    q, v = configuration(base)
    KIN.update(q, v)
    fp[:, 0] = KIN.foot_positions_world()[0] + np.array([0, 0, 0.05])
    plan = dataclasses.replace(plan, foot_pos_world=fp)
    res = WholeBodyController().step(0.0, base, plan)
    assert res.ok, res.status
    assert np.all(res.contact_forces_world[0] == 0.0)
    f = res.contact_forces_world[1:]
    assert np.all(f[:, 2] >= WbcParams().fz_min_n - 1e-3)
    assert np.all(np.abs(f[:, 0:2]) <= WbcParams().friction_mu * f[:, 2:3] + 1e-3)
    assert np.all(np.abs(res.command.tau_ff) <= LIM + 1e-9)
    # the swing foot is accelerated upwards (towards its target)
    KIN.update(q, v, drift=True)
    acc = KIN.foot_jacobians_world()[0] @ res.qdd + KIN.foot_drift_world()[0]
    assert acc[2] > 1.0


def test_nan_input_flagged_and_finite():
    dut = WholeBodyController()
    plan, _ = _feasible_plan(_base())
    res = dut.step(0.0, _base(omega_body=np.array([np.nan, 0, 0])), plan)
    assert not res.ok and res.status == "invalid_input" and _finite_cmd(res.command)
    bad_plan = dataclasses.replace(plan, u=plan.u * np.nan)
    res = dut.step(0.0, _base(), bad_plan)
    assert not res.ok and _finite_cmd(res.command)
    assert np.all(np.isfinite(res.contact_forces_world))
    # recovers on the next good input
    assert dut.step(0.002, _base(), plan).ok


def test_infeasible_problems_handled():
    base = _base()
    plan, _ = _feasible_plan(base)
    # (the QP is feasible whenever its bounds are consistent: the accelerations are free)
    # a solver that does not converge is a failure, with the gravity-compensation fallback
    res = WholeBodyController(WbcParams(osqp_max_iter=1)).step(0.0, base, plan)
    assert not res.ok and res.status != "solved" and _finite_cmd(res.command)
    assert np.all(np.abs(res.command.tau_ff) <= LIM)
    assert np.isclose(res.contact_forces_world[:, 2].sum(), KIN.mass_kg * 9.81)
    # inconsistent bounds (f_min > f_max) are caught before OSQP
    res = WholeBodyController(WbcParams(fz_min_n=10.0, fz_max_n=5.0)).step(0.0, base, plan)
    assert not res.ok and res.status == "invalid_qp" and _finite_cmd(res.command)
    # all four legs in swing: no contact force, finite command
    plan4, _ = _feasible_plan(base)
    plan4 = dataclasses.replace(plan4, contact=np.zeros_like(plan4.contact),
                                u=np.zeros_like(plan4.u))
    res = WholeBodyController().step(0.0, base, plan4)
    assert _finite_cmd(res.command) and np.all(res.contact_forces_world == 0.0)
    assert np.all(np.abs(res.command.tau_ff) <= LIM)


def test_safe_behaviours():
    cmd = stand_command(_base())
    assert _finite_cmd(cmd) and np.all(cmd.kp > 0)
    assert np.allclose(cmd.q_des, a1.STAND_JOINT_POSITIONS_RAD)
    # gravity compensation: the calf joints push (the same sign on all legs), thighs nearly equal
    assert np.all(cmd.tau_ff[2::3] > 1.0)
    cmd = stand_command(_base(q=np.full(12, np.nan)))
    assert _finite_cmd(cmd) and np.all(cmd.tau_ff == 0.0)
    d = damping_command(1.0, SafeParams(damping_kd_nm_s_rad=3.0))
    assert np.all(d.kp == 0) and np.all(d.kd == 3.0) and np.all(d.tau_ff == 0)
