"""The quadruped nodes' declared safe behaviours, on hand-made inboxes (no transport)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from cabletow import codec, msgs
from cabletow.models import a1
from cabletow.nodes import build
from cabletow.quadruped.wbc import standing_plan
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.node import Inbox, to_utime
from cabletow.types import BaseState
from cabletow.runtime import wire


def stand_base(t: float = 0.0) -> BaseState:
    return BaseState(t=t, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.array([0.0, 0.0, 0.30]),
                     v_world=np.zeros(3), omega_body=np.zeros(3), q=a1.STAND_JOINT_POSITIONS_RAD.copy(),
                     dq=np.zeros(12), contact=np.ones(4, bool))


def base_msg(t: float = 0.0) -> msgs.base_state_t:
    return codec.base_state_to_msg(stand_base(t), np.zeros(3))


def goal_msg() -> msgs.mission_goal_t:
    g = msgs.mission_goal_t()
    g.payload_goal, g.speed, g.formation_offset, g.quadrotor_height, g.phase = [3.0, 0.0, 0.0], 0.3, [0.6, 0, -1.4], 1.4, 1
    return g


def test_wbc_without_plan_holds_a_stand_and_without_state_damps():
    node = build("quadruped_wbc")
    out = node.step(0.0, Inbox({"BASE_STATE": base_msg()}, {}))
    assert node.fallback == "stand_no_plan"
    cmd = out["LOW_CMD"]
    assert np.allclose(cmd.q_des, a1.STAND_JOINT_POSITIONS_RAD) and min(cmd.kp) > 10
    assert sum(cmd.tau_ff) != 0.0  # gravity compensation
    assert out["FAULT_EVENT"][0].kind == "fallback"
    node.step(0.5, Inbox({}, {}))
    assert node.fallback == "damp_no_state"
    out = node.step(0.5 + node.params.blend_s, Inbox({}, {}))  # blended into pure damping
    assert max(out["LOW_CMD"].kp) == 0.0 and min(out["LOW_CMD"].kd) > 0.0 and max(map(abs, out["LOW_CMD"].tau_ff)) == 0.0


def test_wbc_blends_back_from_a_fallback_without_a_jump():
    node = build("quadruped_wbc")
    base = stand_base()
    plan = codec.plan_to_msg(standing_plan(base, horizon=10, dt=0.03))
    node.step(0.0, Inbox({"BASE_STATE": base_msg(0.0)}, {}))               # stand_no_plan
    stand_tau = np.array(node.last_command.tau_ff)
    out = node.step(0.002, Inbox({"BASE_STATE": base_msg(0.002), "QUADRUPED_PLAN": plan}, {}))
    assert node.fallback == ""
    first = np.array(out["LOW_CMD"].tau_ff)
    later = None
    for k in range(2, 200):
        later = np.array(node.step(0.002 * k, Inbox({"BASE_STATE": base_msg(0.002 * k), "QUADRUPED_PLAN": plan}, {}))["LOW_CMD"].tau_ff)
    # Right after re-entry the command is still (almost) the stand's; after blend_s the WBC's.
    assert np.max(np.abs(first - stand_tau)) <= np.max(np.abs(later - stand_tau)) * 0.05 + 1e-6


def test_wbc_exception_path_damps():
    node = build("quadruped_wbc")
    out = node.safe_output(0.0, "boom")
    assert max(out["LOW_CMD"].kp) == 0.0 and node.fallback == "damp_exception"


def test_observer_holds_and_flags_on_stale_input():
    node = build("quadruped_observer")
    grf = codec.contact_forces_to_msg(0.0, np.tile([0.0, 0.0, 12.0 * 9.81 / 4], (4, 1)), np.ones(4, bool))
    for k in range(20):
        out = node.step(0.002 * k, Inbox({"BASE_STATE": base_msg(0.002 * k), "QUADRUPED_GRF": grf}, {}))
    assert out["QUADRUPED_OBSERVER"].valid
    held = list(out["QUADRUPED_OBSERVER"].tau_2)
    out = node.step(0.1, Inbox({}, {}))
    assert node.fallback == "hold_estimate" and not out["QUADRUPED_OBSERVER"].valid
    assert list(out["QUADRUPED_OBSERVER"].tau_2) == held
    assert out["FAULT_EVENT"][0].kind == "fallback"


def test_observer_disabled_publishes_zero():
    node = build("quadruped_observer", {"observer": {"enabled": False}})
    grf = codec.contact_forces_to_msg(0.0, np.tile([5.0, 0.0, 40.0], (4, 1)), np.ones(4, bool))
    for k in range(50):
        out = node.step(0.002 * k, Inbox({"BASE_STATE": base_msg(0.002 * k), "QUADRUPED_GRF": grf}, {}))
    assert not out["QUADRUPED_OBSERVER"].enabled
    assert list(out["QUADRUPED_OBSERVER"].tau_2) == [0.0, 0.0, 0.0]


def test_estimator_publishes_nothing_without_low_state():
    node = build("quadruped_estimator")
    assert node.step(0.0, Inbox({}, {})) == {} and node.fallback == "no_low_state"


def test_mpc_solves_then_shifts_then_stands_on_failures(monkeypatch):
    node = build("quadruped_mpc")
    inbox = lambda t: Inbox({"BASE_STATE": base_msg(t), "MISSION_GOAL": goal_msg()}, {})  # noqa: E731
    out = node.step(0.0, inbox(0.0))
    assert out["QUADRUPED_PLAN"].source == 0 and node.fallback == ""
    assert out["QUADRUPED_TRAJECTORY"].n == node.params.mpc.horizon_n + 1
    # Make every later solve fail the way an infeasible QP does.
    real = node.mpc.solve
    monkeypatch.setattr(node.mpc, "solve", lambda *a, **k: node.mpc._fail("primal infeasible"))
    sources = [node.step(0.03 * k, inbox(0.03 * k))["QUADRUPED_PLAN"].source for k in range(1, 9)]
    limit = node.params.mpc.max_shift_failures
    assert sources[:limit] == [1] * limit and set(sources[limit:]) == {2}
    monkeypatch.setattr(node.mpc, "solve", real)
    out = node.step(0.3, inbox(0.3))
    assert out["QUADRUPED_PLAN"].source == 0 and out["FAULT_EVENT"][-1].kind == "recovered"


def test_mpc_nan_state_never_publishes_garbage():
    node = build("quadruped_mpc")
    drv = NodeDriver(node)
    good = base_msg(0.0)
    drv.on_message("MISSION_GOAL", wire.encode(goal_msg()))
    drv.on_message("BASE_STATE", wire.encode(good))
    assert any(c == "QUADRUPED_PLAN" for c, _ in drv.step(0))
    bad = base_msg(0.03)
    bad.p = [math.nan, 0.0, 0.3]
    assert drv.on_message("BASE_STATE", wire.encode(bad)) is None  # rejected at decode
    assert drv.counters.nonfinite == 1
    sources = []
    late = node.params.state_max_age_s  # the last good state is too old from here on
    for k in range(1, node.params.mpc.max_shift_failures + 3):
        out = dict(drv.step(to_utime(late + 0.03 * k)))
        plan = msgs.quadruped_plan_t.decode(out["QUADRUPED_PLAN"])
        assert np.all(np.isfinite(np.array(plan.x))) and np.all(np.isfinite(np.array(plan.u)))
        sources.append(plan.source)
    # like a failed solve: the last plan shifted to now first (feet mid-swing stay in the air), then stand
    limit = node.params.mpc.max_shift_failures
    assert sources[:limit] == [1] * limit and set(sources[limit:]) == {2}


def test_mpc_safe_output_without_any_state_is_silent():
    node = build("quadruped_mpc")
    assert node.safe_output(0.0, "no state") == {}


@pytest.mark.parametrize("name", ["quadruped_estimator", "quadruped_observer", "quadruped_mpc", "quadruped_wbc"])
def test_registered_and_rebuildable_from_params(name):
    from cabletow.params import to_dict as params_to_dict
    node = build(name)
    again = build(name, params_to_dict(node.params))
    assert again.params == node.params and again.name == name


def test_observer_keeps_its_estimate_through_a_lost_state_sample():
    """A BASE_STATE lost on the way leaves the previous one in the inbox: the observer must
    neither restart nor flag (it did, and restarted every time 5 % of messages were garbled)."""
    node = build("quadruped_observer")
    grf = codec.contact_forces_to_msg(0.0, np.tile([0.0, 0.0, 12.0 * 9.81 / 4], (4, 1)), np.ones(4, bool))
    for k in range(20):
        out = node.step(0.002 * k, Inbox({"BASE_STATE": base_msg(0.002 * k), "QUADRUPED_GRF": grf}, {}))
    held = list(out["QUADRUPED_OBSERVER"].tau_2)
    out = node.step(0.040, Inbox({"BASE_STATE": base_msg(0.038), "QUADRUPED_GRF": grf}, {}))
    assert node.fallback == "" and out["QUADRUPED_OBSERVER"].valid and "FAULT_EVENT" not in out
    assert list(out["QUADRUPED_OBSERVER"].tau_2) == held


def _low_state_msg(t: float) -> msgs.low_state_t:
    m = msgs.low_state_t()
    m.utime = to_utime(t)
    m.imu_quat, m.imu_gyro, m.imu_accel = [1.0, 0, 0, 0], [0.0, 0.0, 0.1], [0.0, 0.0, 9.81]
    m.q, m.dq = list(a1.STAND_JOINT_POSITIONS_RAD), [0.0] * 12
    m.tau_est, m.foot_force = [0.0] * 12, [30.0] * 4
    return m


def test_estimator_bridges_a_lost_low_state_then_goes_silent_when_it_is_stale():
    node = build("quadruped_estimator")
    for k in range(10):
        out = node.step(0.002 * k, Inbox({"LOW_STATE": _low_state_msg(0.002 * k)}, {}))
    last = out["BASE_STATE"]
    # the 0.020 s sample was lost: the 0.018 s one is still in the inbox
    out = node.step(0.020, Inbox({"LOW_STATE": _low_state_msg(0.018)}, {}))
    bridged = out["BASE_STATE"]
    assert bridged.utime == to_utime(0.020) and bridged.utime > last.utime
    dt = 0.002
    assert np.allclose(bridged.p, np.asarray(last.p) + np.asarray(last.v) * dt)
    assert node.status_values()["extrapolated_samples"] == 1
    # beyond low_state_max_age_s without a new sample: nothing (consumers take their fallbacks)
    assert node.step(0.018 + node.params.low_state_max_age_s + 0.002,
                     Inbox({"LOW_STATE": _low_state_msg(0.018)}, {})) == {}


def test_wbc_undoes_a_one_tick_state_loss_in_one_tick():
    """One missing state sample -> one damping tick; back on the plan, the command must not
    spend blend_s half-damped (that sagged the trotting robot until it tipped over)."""
    node = build("quadruped_wbc")
    base = stand_base()
    plan = codec.plan_to_msg(standing_plan(base, horizon=10, dt=0.03))
    step = lambda t, **kw: node.step(t, Inbox({"QUADRUPED_PLAN": plan, **kw}, {}))  # noqa: E731
    for k in range(200):
        out = step(0.002 * k, BASE_STATE=base_msg(0.002 * k))
    normal = np.array(out["LOW_CMD"].kp)
    assert node.fallback == "" and normal.min() > 0
    step(0.400)  # no state this tick
    assert node.fallback == "damp_no_state"
    out = step(0.402, BASE_STATE=base_msg(0.402))
    out = step(0.404, BASE_STATE=base_msg(0.404))
    assert node.fallback == "" and np.allclose(out["LOW_CMD"].kp, normal)


def test_wbc_acts_on_a_late_state_carried_forward_not_damping():
    """A 20 ms late state (a delayed link) is predicted to now; only one older than
    state_max_age_s means damping."""
    node = build("quadruped_wbc")
    base = stand_base()
    plan = codec.plan_to_msg(standing_plan(base, horizon=10, dt=0.03))
    moving = codec.base_state_to_msg(dataclasses.replace(stand_base(0.0), v_world=np.array([0.3, 0.0, 0.0])), np.zeros(3))
    node.step(0.020, Inbox({"QUADRUPED_PLAN": plan, "BASE_STATE": moving}, {}))
    assert node.fallback == ""
    node.step(0.020 + node.params.state_max_age_s + 0.002, Inbox({"QUADRUPED_PLAN": plan}, {}))
    assert node.fallback == "damp_no_state"


@pytest.mark.parametrize("source", ["estimated", "commanded"])
def test_observer_uses_the_contact_forces_of_its_force_source(source):
    """The same standing robot, whose feet push 10 N more than its weight: the estimate is a
    10 N downward external force, whichever source carries those forces; the other source
    carries the bare weight and must not be the one used."""
    node = build("quadruped_observer", {"force_source": source})
    mass = pin.computeTotalMass(node.observer.kin.model)
    weight = np.tile([0.0, 0.0, mass * 9.81 / 4], (4, 1))
    pushed = weight + np.array([0.0, 0.0, 10.0 / 4])
    for k in range(300):
        base = dataclasses.replace(stand_base(0.002 * k), foot_force_world=pushed if source == "estimated" else weight)
        grf = codec.contact_forces_to_msg(0.002 * k, weight if source == "estimated" else pushed, np.ones(4, bool))
        out = node.step(0.002 * k, Inbox({"BASE_STATE": codec.base_state_to_msg(base, np.zeros(3)),
                                          "QUADRUPED_GRF": grf}, {}))
    np.testing.assert_allclose(out["QUADRUPED_OBSERVER"].force_world, [0.0, 0.0, -10.0], atol=0.2)


def test_observer_rejects_an_unknown_force_source():
    with pytest.raises(ValueError, match="force_source"):
        build("quadruped_observer", {"force_source": "guessed"})


def test_estimator_publishes_the_feet_forces_of_a_standing_robot():
    """The sim's A1 holding its stand: the estimator node's BASE_STATE foot forces (from the
    joint torques) carry the robot's weight, each foot a share, and a bridged (lost) sample
    carries them forward instead of zeros."""
    from cabletow.sim import plant as P

    plant = P.Plant(P.PlantParams(), seed=0)
    node = build("quadruped_estimator")
    weight = pin.computeTotalMass(node.estimator.kin.model) * 9.81
    for k in range(400):
        plant.step(2)
        out = node.step(plant.time, Inbox({"LOW_STATE": codec.low_state_to_msg(plant.low_state())}, {}))
    forces = np.asarray(out["BASE_STATE"].foot_force).reshape(4, 3)
    assert abs(forces[:, 2].sum() - weight) < 0.05 * weight, forces
    assert np.all(forces[:, 2] > 0.1 * weight / 4) and np.abs(forces[:, :2]).max() < 0.1 * weight
    bridged = node.step(plant.time + 0.002, Inbox({"LOW_STATE": codec.low_state_to_msg(plant.low_state())}, {}))
    np.testing.assert_array_equal(bridged["BASE_STATE"].foot_force, out["BASE_STATE"].foot_force)


def test_restarted_estimator_starts_from_the_robots_own_prediction():
    """An estimator (re)started mid-run, with the quadruped's own predicted trajectory on the
    bus, publishes its first state there, moving, not at its start-up position at rest (the
    MPC used to sprint back to the start-up position and the A1 fell)."""
    from cabletow.sim import plant as P
    from cabletow.types import PredictedTrajectory

    plant = P.Plant(P.PlantParams(), seed=0)
    plant.step(2)
    ls = codec.low_state_to_msg(plant.low_state())
    t = plant.time
    n = 11
    ts = t + 0.03 * np.arange(n) - 0.01
    p = np.c_[2.5 + 0.3 * (ts - t), np.full(n, 0.4), np.full(n, 0.3)]
    traj = codec.trajectory_to_msg(PredictedTrajectory(float(ts[0]), 0.03, p, np.tile([0.3, 0.0, 0.0], (n, 1))), 0)
    node = build("quadruped_estimator")
    out = node.step(t, Inbox({"LOW_STATE": ls, "QUADRUPED_TRAJECTORY": traj}, {}))
    first = out["BASE_STATE"]
    assert np.allclose(first.p[:2], [2.5, 0.4], atol=0.05), first.p
    assert first.v[0] > 0.15, first.v
    assert node.status_values()["started_from_prediction"] == 1.0
    # without it (a cold start), the start-up position at rest, as before
    cold = build("quadruped_estimator").step(t, Inbox({"LOW_STATE": ls}, {}))["BASE_STATE"]
    assert np.allclose(cold.p[:2], [0.0, 0.0], atol=0.05) and abs(cold.v[0]) < 0.05
    # a prediction that arrives later does not move a running estimator
    node.step(t + 0.002, Inbox({"LOW_STATE": codec.low_state_to_msg(plant.low_state()), "QUADRUPED_TRAJECTORY": traj}, {}))
    assert node.status_values()["started_from_prediction"] == 1.0
