"""Problem (9) by RTI-SQP/OSQP: declared constraints hold, standing/trot forces, failure paths."""

import math

import numpy as np
import pytest

from cabletow.math.so3 import euler_zyx_to_quat
from cabletow.models import a1
from cabletow.quadruped.centroidal import base_from_state
from cabletow.quadruped.mpc import (
    MpcCommand,
    QuadrupedMpc,
    QuadrupedMpcParams,
    plan_force_world,
    reference_from_goal,
    shifted_plan,
    stand_plan,
)
from cabletow.quadruped.gait import GaitParams
from cabletow.types import Obstacle, PredictedTrajectory

ZERO = np.zeros(3)


@pytest.fixture(scope="module")
def mpc_factory():
    return lambda **kw: QuadrupedMpc(QuadrupedMpcParams(**kw))


def _solve_n(mpc, base_fn, cmd, n, t0=0.0, **kw):
    res = None
    for i in range(n):
        t = t0 + 0.02 * i
        res = mpc.solve(t, base_fn(t), ZERO, ZERO, cmd, **kw)
        assert res.ok, res.status
    return res


def test_standing_forces_balance_gravity(mpc_factory, stand_base):
    mpc = mpc_factory()
    res = _solve_n(mpc, stand_base, MpcCommand(gait="stand"), 3)
    plan = res.plan
    assert plan.contact.all()
    f_world = plan_force_world(plan, 0)
    weight = mpc.model.mass_kg * 9.81
    assert f_world.sum(axis=0)[2] == pytest.approx(weight, rel=0.03)
    assert np.all(f_world[:, 2] > 0.15 * weight)  # every foot carries load
    assert np.all(np.isfinite(plan.x)) and res.residual < 1e-2
    assert res.predicted_com.p_world.shape == (plan.horizon + 1, 3)


def test_observed_tau2_shifts_force_reference(mpc_factory, stand_base):
    """An upward tau_2 (e.g. a payload pulling up) must reduce the planned normal force."""
    mpc = mpc_factory()
    cmd = MpcCommand(gait="stand")
    base = stand_base(0.0)
    r0 = mpc.solve(0.0, base, ZERO, ZERO, cmd)
    mpc2 = mpc_factory()
    r1 = mpc2.solve(0.0, base, ZERO, np.array([0.0, 0.0, 2.0]), cmd)
    assert r0.ok and r1.ok
    fz0 = plan_force_world(r0.plan, 0)[:, 2].sum()
    fz1 = plan_force_world(r1.plan, 0)[:, 2].sum()
    assert fz0 - fz1 == pytest.approx(2.0 * mpc.model.mass_kg, rel=0.1)


def test_trot_swing_legs_carry_no_force(mpc_factory, stand_base):
    mpc = mpc_factory()
    res = _solve_n(mpc, stand_base, MpcCommand(gait="trot"), 12)
    plan = res.plan
    assert (~plan.contact).any() and plan.contact.any()
    f = plan.u[:, :12].reshape(-1, 4, 3)
    assert np.all(f[~plan.contact] == 0.0)
    assert np.all(f[plan.contact][:, 2] >= -1e-3)
    np.testing.assert_array_equal(plan.contact, mpc.gait.contact_schedule(plan.t0, plan.dt, plan.horizon))


def _check_constraints(mpc, res, quad, obstacles, tol=2e-3):
    prm = mpc.params
    ftol = prm.residual_tol * prm.force_scale_n  # force rows are checked in units of the scale
    plan = res.plan
    f = plan.u[:, :12].reshape(-1, 4, 3)
    st = plan.contact
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    # (9e) pyramid and normal-force range, (9f)
    assert np.all(np.abs(fx[st]) <= prm.friction_mu * fz[st] + ftol)
    assert np.all(np.abs(fy[st]) <= prm.friction_mu * fz[st] + ftol)
    assert np.all(fz[st] >= -ftol) and np.all(fz[st] <= prm.f_max_n + ftol)
    assert np.all(f[~st] == 0.0)
    # joint position and velocity limits
    q = plan.x[1:, 12:]
    lo = np.minimum(mpc.model.q_lower + prm.joint_limit_margin_rad, plan.x[0, 12:])
    hi = np.maximum(mpc.model.q_upper - prm.joint_limit_margin_rad, plan.x[0, 12:])
    assert np.all(q >= lo - tol) and np.all(q <= hi + tol)
    assert np.all(np.abs(plan.u[:, 12:]) <= mpc.model.dq_limit + tol)
    # (9c), (9d): the linearised half-spaces are conservative -> true distances hold up to slack
    p = plan.x[1:, 3:5]
    ts = plan.t0 + plan.dt * np.arange(1, plan.horizon + 1)
    if quad is not None:
        # (9c) between centres in 3-D (the x-y rows are its exact slice at the predicted heights)
        pq = np.array([quad.at(t)[0] for t in ts])
        assert np.all(np.linalg.norm(plan.x[1:, 3:6] - pq, axis=1) >= prm.separation_r1_m - res.max_slack_m - tol)
    for o in obstacles:
        d = np.linalg.norm(p - o.center_world[:2], axis=1)
        assert np.all(d >= prm.obstacle_r2_m + o.radius_m - res.max_slack_m - tol)
    assert res.residual <= prm.residual_tol


@pytest.mark.parametrize("seed", range(4))
def test_declared_constraints_hold_on_random_instances(mpc_factory, stand_base, seed):
    rng = np.random.default_rng(seed)
    mpc = mpc_factory()
    th = np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.5, 0.5)])
    base0 = stand_base(0.0, quat_wxyz=euler_zyx_to_quat(th), p_world=np.array([0.0, 0.0, 0.3]),
                       v_world=rng.uniform(-0.2, 0.2, 3) * [1, 1, 0.2], omega_body=rng.normal(0, 0.2, 3),
                       q=a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.05, 12))
    quad_xy = rng.uniform(0.75, 1.2) * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
    quad = PredictedTrajectory(0.0, 0.05, np.tile([*quad_xy, 1.0], (11, 1)), np.zeros((11, 3)))
    obstacles = [Obstacle(np.array([*rng.uniform(-1.5, 1.5, 2) + [2.0, 0.0], 0.0]), 0.2) for _ in range(3)]
    cmd = MpcCommand(tuple(rng.uniform(-0.3, 0.3, 2)), gait="trot")
    tau1, tau2 = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3)
    for i in range(6):
        res = mpc.solve(0.02 * i, base0, tau1, tau2, cmd, quad, obstacles)
        assert res.ok, res.status
        _check_constraints(mpc, res, quad, obstacles)
    assert res.max_slack_m < 1e-3  # feasible instance: the soft constraints are not violated


def test_separation_keeps_the_quadruped_away_from_the_quadrotor(stand_base):
    """The quadrotor predicted on the commanded path: the planned CoM stops short of r_1."""
    prm = QuadrupedMpcParams(gait=GaitParams(in_place_cycles=0.0, ramp_cycles=1e-3))
    n, dt = prm.horizon_n, prm.dt_s
    quad = PredictedTrajectory(0.0, dt, np.tile([0.74, 0.0, 0.5], (n + 1, 1)), np.zeros((n + 1, 3)))
    cmd = MpcCommand((0.5, 0.0), gait="trot")
    plans = {}
    for name, q in (("with", quad), ("without", None)):
        mpc = QuadrupedMpc(prm)
        for i in range(5):
            res = mpc.solve(0.02 * i, stand_base(0.02 * i), ZERO, ZERO, cmd, q, [])
            assert res.ok, res.status
        plans[name] = res
    _check_constraints(mpc, plans["with"], quad, [])
    dz = 0.5 - plans["with"].plan.x[1:, 5]
    r_xy = np.sqrt(prm.separation_r1_m ** 2 - dz ** 2)
    assert np.all(plans["with"].plan.x[1:, 3] <= 0.74 - r_xy + 1e-3)
    assert plans["without"].plan.x[-1, 3] > 0.74 - prm.separation_r1_m + 0.02  # it would go further


def test_separation_ignores_a_quadrotor_high_overhead(stand_base):
    """(9c) is 3-D: a quadrotor 1.4 m above the CoM does not push the quadruped away."""
    prm = QuadrupedMpcParams(gait=GaitParams(in_place_cycles=0.0, ramp_cycles=1e-3))
    n, dt = prm.horizon_n, prm.dt_s
    quad = PredictedTrajectory(0.0, dt, np.tile([0.3, 0.0, 1.7], (n + 1, 1)), np.zeros((n + 1, 3)))
    ends = {}
    for name, q in (("with", quad), ("without", None)):
        mpc = QuadrupedMpc(prm)
        for i in range(5):
            res = mpc.solve(0.02 * i, stand_base(0.02 * i), ZERO, ZERO, MpcCommand((0.5, 0.0), gait="trot"), q, [])
            assert res.ok, res.status
        ends[name] = res.plan.x[-1, 3]
    assert ends["with"] == pytest.approx(ends["without"], abs=1e-6)


def test_nan_state_fails_without_reaching_osqp(mpc_factory, stand_base):
    mpc = mpc_factory()
    calls = []
    real = mpc._solver

    class Spy:
        def update(self, **kw):
            for v in kw.values():
                assert np.all(np.isfinite(v))
            calls.append(kw)
            return real.update(**kw)

        def __getattr__(self, name):
            return getattr(real, name)

    mpc._solver = Spy()
    bad = stand_base(0.0, v_world=np.array([np.nan, 0.0, 0.0]))
    res = mpc.solve(0.0, bad, ZERO, ZERO)
    assert not res.ok and res.plan is None and calls == []
    res = mpc.solve(0.0, stand_base(0.0), np.array([np.inf, 0, 0]), ZERO)
    assert not res.ok and calls == []
    res = mpc.solve(0.0, stand_base(0.0), ZERO, ZERO, MpcCommand((math.nan, 0.0)))
    assert not res.ok and calls == []
    quad = PredictedTrajectory(0.0, 0.03, np.full((11, 3), np.nan), np.zeros((11, 3)))
    res = mpc.solve(0.0, stand_base(0.0), ZERO, ZERO, MpcCommand(), quad)
    assert not res.ok and calls == []
    res = mpc.solve(0.0, stand_base(0.0), ZERO, ZERO)  # recovers on good input
    assert res.ok and len(calls) == 1


def test_infeasible_instance_is_flagged(mpc_factory, stand_base):
    """Base moving at 10 m/s with all feet planted needs joint speeds above the motor limit."""
    mpc = mpc_factory()
    res = mpc.solve(0.0, stand_base(0.0, v_world=np.array([10.0, 0.0, 0.0])), ZERO, ZERO,
                    MpcCommand(gait="stand"))
    assert not res.ok and res.plan is None
    assert "infeasible" in res.status or res.status in ("residual_too_large", "maximum iterations reached")


def test_fallback_plans_are_finite(mpc_factory, stand_base):
    mpc = mpc_factory()
    res = _solve_n(mpc, stand_base, MpcCommand(gait="trot"), 8)
    sh = shifted_plan(res.plan, res.plan.t0 + 0.07)
    assert sh.x.shape == res.plan.x.shape and sh.u.shape == res.plan.u.shape
    np.testing.assert_allclose(sh.x[0], res.plan.x[2])
    assert np.all(np.isfinite(sh.x)) and np.all(np.isfinite(sh.u))
    base = stand_base(1.0)
    st = stand_plan(base, 1.0, mpc.model)
    assert st.contact.all() and np.all(np.isfinite(st.u))
    assert plan_force_world(st, 0)[:, 2].sum() == pytest.approx(mpc.model.mass_kg * 9.81, rel=1e-6)
    # bad input: stand plan stays finite
    assert np.all(np.isfinite(stand_plan(stand_base(0.0, q=np.full(12, np.nan)), 0.0, mpc.model).x))
    # failures: shifted previous plan first, then the stand plan
    bad = stand_base(res.plan.t0 + 0.02, p_world=np.array([np.nan, 0, 0]))
    t = res.plan.t0 + 0.02
    assert not mpc.solve(t, bad, ZERO, ZERO).ok
    fb = mpc.fallback_plan(t, stand_base(t))
    assert fb.t0 == t and fb.x[0, 3] == pytest.approx(res.plan.x[1, 3])  # shifted by one knot
    for i in range(mpc.params.max_shift_failures + 1):
        mpc.solve(t, bad, ZERO, ZERO)
    fb = mpc.fallback_plan(t, stand_base(t))
    assert fb.contact.all() and np.allclose(fb.x[:, 6:12], 0.0)


def test_reference_from_goal():
    cmd = reference_from_goal(np.zeros(3), np.array([4.0, 0.0]), 0.3)
    assert cmd.v_world_xy == pytest.approx((0.3, 0.0))
    near = reference_from_goal(np.zeros(3), np.array([0.0, 0.25]), 0.3, slow_radius_m=0.5)
    assert near.v_world_xy == pytest.approx((0.0, 0.15))
    assert reference_from_goal(np.zeros(3), np.array([0.01, 0.0]), 0.3).v_world_xy == (0.0, 0.0)


def test_closed_loop_on_model_stand_then_trot_in_place(mpc_factory, stand_base):
    """Integrate (1) with the MPC's first input: 2 s standing, 2 s trotting in place."""
    mpc = mpc_factory()
    m = mpc.model
    x = m.state_from_base(stand_base(0.0))
    dq = np.zeros(12)
    t, ctrl, sub = 0.0, 0.02, 5
    failures = 0
    heights, tilts = [], []
    swing_seen = False
    for i in range(200):
        cmd = MpcCommand(gait="stand") if t < 2.0 else MpcCommand(gait="trot")
        base = base_from_state(m, x, dq, t)
        res = mpc.solve(t, base, ZERO, ZERO, cmd)
        if res.ok:
            u = res.plan.u[0]
            swing_seen |= not res.plan.contact[0].all()
        else:
            failures += 1
            u = mpc.fallback_plan(t, base).u[0]
        for _ in range(sub):
            x = x + ctrl / sub * m.f(x, u, ZERO, ZERO)
        dq = u[12:]
        t += ctrl
        heights.append(x[5])
        tilts.append(np.degrees(np.abs(x[:2]).max()))
    assert failures == 0 and swing_seen
    assert min(heights) > 0.25 and max(heights) < 0.32
    assert max(tilts) < 3.0
    assert np.linalg.norm(x[3:5]) < 0.1  # trotting in place stays in place
    feet = m.foot_positions_world(x)
    assert np.all(np.abs(feet[:, 2] - a1.FOOT_RADIUS_M) < 0.03)
