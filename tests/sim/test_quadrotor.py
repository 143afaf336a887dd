"""Quadrotor: mixer, hover at m g, thrust and torque responses."""

import numpy as np

from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.sim import plant as P
from cabletow.sim import world as W

QM = QuadrotorModel()


def test_mixer_realises_wrench_in_range():
    A = W.allocation_matrix(QM)
    for w in ([QM.mass_kg * 9.81, 0, 0, 0], [20.0, 0.3, -0.2, 0.05], [10.0, -0.1, 0.1, -0.02]):
        f = W.mix(w[0], np.array(w[1:]), QM)
        assert np.all(f >= 0) and np.all(f <= QM.rotor_max_thrust_n)
        np.testing.assert_allclose(A @ f, w, atol=1e-9)
    # pure positive roll torque: left rotors (+y) push harder
    f = W.mix(20.0, np.array([0.5, 0, 0]), QM)
    xy = W.rotor_positions_xy(QM)
    assert np.all(f[xy[:, 1] > 0] > f[xy[:, 1] < 0].max())


def test_mixer_saturates_and_sheds_yaw_first():
    f = W.mix(100.0, np.zeros(3), QM)
    np.testing.assert_allclose(f, QM.rotor_max_thrust_n)
    f = W.mix(40.0, np.array([0.0, 0.0, 0.5]), QM)  # too much yaw near full thrust
    A = W.allocation_matrix(QM)
    w = A @ f
    assert np.all(f <= QM.rotor_max_thrust_n + 1e-12)
    np.testing.assert_allclose(w[:3], [40.0, 0, 0], atol=1e-9)  # thrust, roll, pitch kept
    assert 0.0 <= w[3] < 0.5
    assert np.all(W.mix(np.nan, np.zeros(3), QM) == 0.0)
    assert np.all(W.mix(-5.0, np.zeros(3), QM) == 0.0)


def _airborne_plant():
    dut = P.Plant(P.PlantParams(world=W.WorldParams(cable=W.CableParams(quadrotor_length_m=10.0))))
    dut.set_quadrotor_pose(np.array([-1.0, -1.0, 1.0]))
    return dut


def test_hover_with_constant_thrust_mg():
    dut = _airborne_plant()
    dut.apply_quadrotor_wrench(QM.mass_kg * GRAVITY_M_S2, np.zeros(3))
    for _ in range(100):
        dut.apply_low_command(P.stand_hold_command(dut.time))
        dut.step(10)
    s = dut.quadrotor_truth()
    np.testing.assert_allclose(s.p_world, [-1.0, -1.0, 1.0], atol=1e-3)
    np.testing.assert_allclose(s.v_world, 0.0, atol=1e-3)
    np.testing.assert_allclose(s.quat_wxyz, [1, 0, 0, 0], atol=1e-6)
    assert not s.landed
    assert not dut.ground_truth().cable_quadrotor.taut


def test_thrust_and_torque_responses():
    dut = _airborne_plant()
    extra = 0.2 * QM.mass_kg * GRAVITY_M_S2
    dut.apply_quadrotor_wrench(QM.mass_kg * GRAVITY_M_S2 + extra, np.zeros(3))
    dut.step(500)
    z = dut.quadrotor_truth().p_world[2]
    np.testing.assert_allclose(z - 1.0, 0.5 * 0.2 * GRAVITY_M_S2 * 0.5**2, rtol=0.02)
    dut = _airborne_plant()
    tau = np.array([0.01, -0.02, 0.005])
    dut.apply_quadrotor_wrench(QM.mass_kg * GRAVITY_M_S2, tau)
    dut.step(100)
    omega = dut.quadrotor_truth().omega_body
    np.testing.assert_allclose(omega, tau / np.array(QM.inertia_kg_m2) * 0.1, rtol=0.05)


def test_landed_quadrotor_is_landed():
    dut = P.Plant(P.PlantParams())
    dut.step(20)
    assert dut.quadrotor_truth().landed
