"""Lidar pose noise, point cloud geometry, model agreement with pinocchio, bench."""

import numpy as np

from cabletow.sim import plant as P
from cabletow.sim import world as W


def test_point_cloud_sees_wall_not_self():
    wall = W.Wall(center_xy_m=(2.0, 0.0), size_m=(0.2, 1.0, 2.0))
    dut = P.Plant(P.PlantParams(world=W.WorldParams(walls=(wall,))), 0)
    dut.step(2)
    pc = dut.point_cloud("quadruped")
    assert pc.points_world.shape[1] == 3 and len(pc.points_world) > 5
    r = np.linalg.norm(pc.points_world - pc.origin_world, axis=1)
    assert np.all(r > 0.5) and np.all(r <= 6.0 + 0.05)
    on_wall = np.abs(pc.points_world[:, 0] - 1.9) < 0.05
    assert on_wall.sum() >= 5
    # quadrotor lidar: its own box is never hit
    pq = dut.point_cloud("quadrotor")
    rq = np.linalg.norm(pq.points_world - pq.origin_world, axis=1)
    assert np.all(rq > 0.1)


def test_lidar_pose_noise_statistics():
    dut = P.Plant(P.PlantParams(), 0)
    truth = dut.ground_truth().quadruped_trunk.p_world
    rng = np.random.default_rng(3)
    err = np.array([dut.lidar_pose("quadruped", rng).p_world - truth for _ in range(2000)])
    std = P.LidarParams().position_noise_m
    np.testing.assert_allclose(err.std(axis=0), std, rtol=0.1)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=4 * std / np.sqrt(2000))


def test_mujoco_matches_pinocchio():
    r = P.mass_inertia_agreement()
    assert abs(r["mass_mujoco_kg"] - r["mass_pinocchio_kg"]) < 1e-9
    assert r["full_mass_matrix_max_abs_diff"] < 1e-9


def test_bench_reports():
    r = P.bench_sim_step(n_steps=50)
    assert r["unit"] == "us" and r["p50"] > 0 and r["p99"] >= r["p50"]
    assert r["realtime_factor"] > 0
