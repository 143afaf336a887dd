"""Cables: slack carries nothing, taut pulls, a hanging payload's tension is its weight."""

import mujoco
import numpy as np

from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.sim import plant as P
from cabletow.sim import world as W


def test_slack_cable_carries_zero_force():
    dut = P.Plant(P.PlantParams(), seed=0)
    dut.step(200)
    gt = dut.ground_truth()
    for c in (gt.cable_quadruped, gt.cable_quadrotor):
        assert c.length_m < c.rest_length_m
        assert not c.taut
        assert c.tension_n == 0.0
        assert np.all(c.force_on_robot_world_n == 0.0)


def test_taut_cable_pulls_robot_and_payload_towards_each_other():
    dut = P.Plant(P.PlantParams(), seed=0)
    # put the payload 0.12 m further back: the quadruped's cable becomes (just) taut
    p0 = dut.ground_truth().payload.p_world
    dut.set_payload_pose(p0 + np.array([-0.12, 0.0, 0.0]))
    dut.step(5)
    c = dut.ground_truth().cable_quadruped
    assert c.taut and c.tension_n > 1.0
    u = (c.payload_end_world_m - c.robot_end_world_m) / c.length_m
    np.testing.assert_allclose(c.force_on_robot_world_n, c.tension_n * u, atol=1e-9)
    np.testing.assert_allclose(c.force_on_payload_world_n, -c.force_on_robot_world_n)
    assert c.force_on_robot_world_n[0] < 0.0  # pulls the quadruped backwards (-x)
    assert dut.ground_truth().payload.v_world[0] > 0.0  # and the payload forwards


def _hanging_world(payload_mass_kg: float, model: str = "rigid"):
    wp = W.WorldParams(payload=W.PayloadParams(mass_kg=payload_mass_kg),
                       cable=W.CableParams(quadruped_length_m=20.0, model=model))
    spec = W.build_spec(wp)
    zq = 2.5
    spec.body(W.QUADROTOR_BODY).pos = [-2.0, 0.0, zq]
    hz = 0.5 * wp.payload.size_m[2]
    bz = 0.5 * wp.quadrotor.body_size_m[2]
    spec.body(W.PAYLOAD_BODY).pos = [-2.0, 0.0, zq - bz - wp.cable.quadrotor_length_m - hz]
    # hold the quadrotor still: enormous, gravity-compensated (cable pull moves it < 1 mm)
    q = spec.body(W.QUADROTOR_BODY)
    q.mass, q.inertia, q.gravcomp = 1e6, [1e4, 1e4, 1e4], 1.0
    m = spec.compile()
    return m, W.index(m), mujoco.MjData(m)


def _settle(m, idx, d, steps: int) -> None:
    """From the initial pose, ``steps`` physics steps with the A1 holding its stand by a joint PD."""
    d.qpos[:] = W.initial_qpos(m, idx)
    for _ in range(steps):
        err = W.a1.STAND_JOINT_POSITIONS_RAD - d.qpos[idx.joint_qpos]
        d.ctrl[idx.motor_actuators] = 60.0 * err - 2.0 * d.qvel[idx.joint_dof]
        mujoco.mj_step(m, d)


def test_hanging_payload_tension_equals_weight():
    for mass in (1.5, 3.0):
        m, idx, d = _hanging_world(mass)
        _settle(m, idx, d, 2000)
        c = P.cable_truth(m, d, idx, W.CABLE_QUADROTOR)
        weight = mass * GRAVITY_M_S2
        assert c.taut
        assert abs(c.tension_n - weight) < 0.02 * weight, (c.tension_n, weight)
        np.testing.assert_allclose(c.force_on_payload_world_n, [0, 0, weight], atol=0.02 * weight)
        assert not P.cable_truth(m, d, idx, W.CABLE_QUADRUPED).taut


def test_an_elastic_cable_stretches_by_weight_over_stiffness_and_pushes_nothing_when_slack():
    k = W.CableParams().quadrotor_stiffness_n_m
    for mass in (1.5, 3.0):
        m, idx, d = _hanging_world(mass, model="elastic")
        tid = idx.cable_tendons[W.CABLE_QUADROTOR]
        m.tendon_damping[tid] = W.CableParams().quadrotor_damping_n_s_m  # taut throughout
        _settle(m, idx, d, 3000)
        c = P.cable_truth(m, d, idx, W.CABLE_QUADROTOR)
        weight = mass * GRAVITY_M_S2
        assert c.taut and abs(c.tension_n - weight) < 0.02 * weight, (c.tension_n, weight)
        stretch = float(d.ten_length[tid]) - c.rest_length_m
        assert abs(stretch - weight / k) < 0.03 * weight / k, (stretch, weight / k)   # 9 mm for 1.5 kg
    slack = P.Plant(P.PlantParams(world=W.WorldParams(cable=W.CableParams(model="elastic"))), seed=0)
    slack.step(200)
    for c in (slack.ground_truth().cable_quadruped, slack.ground_truth().cable_quadrotor):
        assert c.length_m < c.rest_length_m and not c.taut and c.tension_n == 0.0
    assert np.all(slack.model.tendon_damping == 0.0)  # slack: no damper either


def _pulled_tensions(params: P.PlantParams, steps: int = 12) -> tuple[P.Plant, list[float]]:
    """A plant whose payload starts 12 cm back (the quadruped's cable pulled past its length),
    and its quadruped cable's tension at each of the next ``steps`` physics steps [N]."""
    dut = P.Plant(params, seed=0)
    p0 = dut.ground_truth().payload.p_world
    dut.set_payload_pose(p0 + np.array([-0.12, 0.0, 0.0]))
    per_step = []
    for _ in range(steps):
        dut.step(1)
        per_step.append(P.cable_tension(dut.model, dut.data, dut.idx, W.CABLE_QUADRUPED))
    return dut, per_step


def test_ground_truth_tension_is_the_mean_over_its_window_of_steps():
    """Ground truth reports the tension averaged over TruthParams.cable_force_window_s of
    physics steps (a single step's constraint force rings on a sliding payload)."""
    dut, per_step = _pulled_tensions(P.PlantParams(truth=P.TruthParams(cable_force_window_s=0.005)))
    c = dut.ground_truth().cable_quadruped
    assert np.ptp(per_step[-5:]) > 0.1   # the tension moves over the window...
    np.testing.assert_allclose(c.tension_n, np.mean(per_step[-5:]), rtol=1e-12)   # ...its mean
    u = (c.payload_end_world_m - c.robot_end_world_m) / c.length_m
    np.testing.assert_allclose(c.force_on_robot_world_n, c.tension_n * u, atol=1e-9)


def test_ground_truth_window_follows_the_cable_model():
    """By default an elastic cable's truth is the last step's spring tension (it has no solver
    ringing to remove, and a window's lag would be an error of its own); a rigid cable's is the
    10 ms mean of its ringing constraint force."""
    for model, window_steps in (("elastic", 1), ("rigid", 10)):
        dut, per_step = _pulled_tensions(P.PlantParams(world=W.WorldParams(cable=W.CableParams(model=model))))
        assert np.ptp(per_step[-window_steps - 1:]) > 0.01, model   # the tension moves...
        np.testing.assert_allclose(dut.ground_truth().cable_quadruped.tension_n,
                                   np.mean(per_step[-window_steps:]), rtol=1e-12)
