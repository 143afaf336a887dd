"""Reproducibility bit for bit; pushes, added mass and wind happen when the scenario says."""

import mujoco
import numpy as np

from cabletow.sim import plant as P
from cabletow.sim import scenarios as S


def _run(seed: int, n: int = 300):
    s = S.apply_overrides(S.scenario("outdoor"), {"push.force": "30", "push.times": "0.05"})
    dut = P.Plant(S.plant_params(s), seed)
    dut.apply_quadrotor_wrench(20.0, np.array([0.001, 0.0, 0.0]))
    states = []
    for i in range(n // 2):
        dut.apply_low_command(P.stand_hold_command(dut.time))
        dut.step(2)
        ls = dut.low_state()
        states.append(np.concatenate([dut.data.qpos, dut.data.qvel, ls.imu_accel, ls.imu_gyro,
                                      ls.foot_force, dut.wind_velocity()]))
    pc = dut.point_cloud("quadrotor").points_world
    return np.array(states), pc


def test_same_seed_identical_bit_for_bit():
    a, pa = _run(7)
    b, pb = _run(7)
    assert np.array_equal(a, b)
    assert np.array_equal(pa, pb)
    c, _ = _run(8)
    assert not np.array_equal(a, c)


def test_push_happens_when_scheduled():
    s = S.apply_overrides(S.scenario("push"), {"push.times": "0.2,0.6", "push.force": "40"})
    dut = P.Plant(S.plant_params(s), 0)
    seen = []
    for _ in range(500):
        dut.apply_low_command(P.stand_hold_command(dut.time))
        dut.step(2)
        gt = dut.ground_truth()
        seen.append((gt.t, gt.push_force_world_n[1], gt.quadruped_trunk.v_world[1]))
    seen = np.array(seen)
    # the force sampled during step k is the one applied over [t_k - dt, t_k)
    on = seen[:, 1] > 0
    t_on = seen[on, 0]
    assert np.all(seen[on, 1] == 40.0)
    assert t_on.min() > 0.2 and t_on.max() <= 0.6 + 0.3 + 0.003
    assert not np.any((seen[:, 0] > 0.51) & (seen[:, 0] < 0.6) & on)
    # the trunk is pushed sideways (+y) during the first push
    i = np.searchsorted(seen[:, 0], 0.45)
    assert seen[i, 2] > 0.05
    assert abs(seen[np.searchsorted(seen[:, 0], 0.19), 2]) < 0.02


def test_added_mass_arrives_at_its_time():
    s = S.apply_overrides(S.scenario("payload"), {"payload.added_at": "0.3"})
    assert s.payload.added_mass == 2.0
    dut = P.Plant(S.plant_params(s), 0)
    dut.step(290)
    gt = dut.ground_truth()
    assert not gt.added_mass_present and gt.payload_mass_kg == 1.5
    dut.step(20)
    gt = dut.ground_truth()
    assert gt.added_mass_present and abs(gt.payload_mass_kg - 3.5) < 1e-12
    dut.step(500)
    # the floor now carries 3.5 kg of payload
    d, m = dut.data, dut.model
    fz = 0.0
    f6 = np.zeros(6)
    pay = {m.geom("payload_box").id, m.geom("payload_runner").id}
    for k in range(d.ncon):
        c = d.contact[k]
        if {c.geom1, c.geom2} & pay and c.efc_address >= 0:
            mujoco.mj_contactForce(m, d, k, f6)
            fz += (c.frame.reshape(3, 3).T @ f6[:3])[2]
    assert abs(fz - 3.5 * 9.81) < 0.03 * 3.5 * 9.81


def test_wind_drags_the_quadrotor():
    s = S.apply_overrides(S.scenario("indoor"), {"wind.speed": "5"})
    dut = P.Plant(S.plant_params(s), 0)
    dut.set_quadrotor_pose(np.array([-1.0, -1.0, 1.0]))
    dut.step(1)
    gt = dut.ground_truth()
    np.testing.assert_allclose(gt.wind_velocity_world_m_s, [0, 5.0, 0], atol=1e-12)
    c = dut.params.disturbances.wind.drag_coeff_n_s2_m2
    np.testing.assert_allclose(gt.wind_force_world_n, [0, c * 25.0, 0], rtol=1e-3, atol=1e-9)
