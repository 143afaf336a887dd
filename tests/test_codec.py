"""Round trip of every conversion in cabletow/codec.py (LCM message <-> library value)."""

import dataclasses

import numpy as np

from cabletow import codec, msgs
from cabletow import types as T

rng = np.random.default_rng(0)


def assert_same(a, b) -> None:
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        np.testing.assert_allclose(np.asarray(va, dtype=float), np.asarray(vb, dtype=float), err_msg=f.name)


def through_wire(m):
    return type(m).decode(m.encode())


def test_low_state_and_command() -> None:
    ls = T.LowState(0.5, rng.normal(size=4), rng.normal(size=3), rng.normal(size=3), rng.normal(size=12),
                    rng.normal(size=12), rng.normal(size=12), rng.normal(size=4))
    assert_same(ls, codec.low_state_from_msg(through_wire(codec.low_state_to_msg(ls))))
    lc = T.LowCommand(0.25, *(rng.normal(size=12) for _ in range(5)))
    assert_same(lc, codec.low_cmd_from_msg(through_wire(codec.low_cmd_to_msg(lc))))


def test_base_state() -> None:
    bs = T.BaseState(1.0, rng.normal(size=4), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3),
                     rng.normal(size=12), rng.normal(size=12), np.array([True, False, True, True]))
    assert_same(bs, codec.base_state_from_msg(through_wire(codec.base_state_to_msg(bs, np.zeros(3)))))


def test_plan() -> None:
    n = 5
    fp = rng.normal(size=(n + 1, 4, 3))
    fp[-1] = fp[-2]
    fv = rng.normal(size=(n + 1, 4, 3))
    fv[-1] = fv[-2]
    plan = T.QuadrupedPlan(2.0, 0.02, rng.normal(size=(n + 1, 24)), rng.normal(size=(n, 24)),
                           rng.random((n, 4)) > 0.5, fp, fv)
    assert_same(plan, codec.plan_from_msg(through_wire(codec.plan_to_msg(plan))))


def test_quadrotor_state_command_and_trajectory() -> None:
    qs = T.QuadrotorState(3.0, rng.normal(size=3), rng.normal(size=3), rng.normal(size=4), rng.normal(size=3),
                          True, True, False, 2.98)
    assert_same(qs, codec.quadrotor_state_from_msg(through_wire(codec.quadrotor_state_to_msg(qs))))
    hover = dataclasses.replace(qs, command_t=None)  # a hover setpoint: no command, 0 on the wire
    assert codec.quadrotor_state_to_msg(hover).command_utime == 0
    assert codec.quadrotor_state_from_msg(through_wire(codec.quadrotor_state_to_msg(hover))).command_t is None
    qc = T.QuadrotorCommand(3.0, 9.5, rng.normal(size=3))
    assert_same(qc, codec.quadrotor_command_from_msg(through_wire(codec.quadrotor_command_to_msg(qc))))
    tr = T.PredictedTrajectory(1.0, 0.05, rng.normal(size=(21, 3)), rng.normal(size=(21, 3)))
    assert_same(tr, codec.trajectory_from_msg(through_wire(codec.trajectory_to_msg(tr, 1))))


def test_obstacles_and_forces() -> None:
    obs = [T.Obstacle(rng.normal(size=3), 0.3), T.Obstacle(rng.normal(size=3), 0.5)]
    back = codec.obstacles_from_msg(through_wire(codec.obstacles_to_msg(1.0, obs)))
    assert len(back) == 2
    for a, b in zip(obs, back):
        assert_same(a, b)
    f, c = rng.normal(size=(4, 3)), np.array([True, True, False, True])
    f2, c2 = codec.contact_forces_from_msg(through_wire(codec.contact_forces_to_msg(0.0, f, c)))
    np.testing.assert_allclose(f, f2)
    assert (c == c2).all()
    assert isinstance(codec.contact_forces_to_msg(0.0, f, c), msgs.contact_forces_t)
