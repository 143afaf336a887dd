"""ObstacleMap: walls and boxes are covered by circles; ground produces nothing; memory decays."""

import numpy as np

from cabletow.quadruped.obstacle_map import ObstacleMap, ObstacleMapParams, detect_obstacles


def _covered(points, obstacles):
    xy = points[:, 0:2]
    ok = np.zeros(len(points), dtype=bool)
    for o in obstacles:
        ok |= np.linalg.norm(xy - o.center_world[0:2], axis=1) <= o.radius_m + 1e-9
    return ok


def _wall(rng):
    # 3 m wall along y at x = 2, 0.1 m thick, 0.5 m high
    n = 1500
    return np.column_stack([2.0 + rng.uniform(-0.05, 0.05, n), rng.uniform(-1.5, 1.5, n),
                            rng.uniform(0.1, 0.5, n)])


def _box(rng):
    n = 400
    return np.column_stack([rng.uniform(-1.2, -0.8, n), rng.uniform(0.8, 1.2, n),
                            rng.uniform(0.1, 0.4, n)])


def test_wall_and_box_covered_ground_ignored():
    rng = np.random.default_rng(1)
    params = ObstacleMapParams()
    wall, box = _wall(rng), _box(rng)
    ground = np.column_stack([rng.uniform(-3, 3, 3000), rng.uniform(-3, 3, 3000),
                              rng.normal(0.0, 0.01, 3000)])
    obs = detect_obstacles(np.vstack([wall, box, ground]), np.array([0, 0, 0.4]), params)
    assert _covered(wall, obs).all()
    assert _covered(box, obs).all()
    assert all(o.radius_m <= params.max_radius_m + params.margin_m + 1e-6 for o in obs)
    # the wall is a row of circles (3 m / 0.6 m per circle at least)
    assert sum(abs(o.center_world[0] - 2.0) < 0.2 for o in obs) >= 5
    # no obstacle far from the wall or the box (ground made none)
    for o in obs:
        near_wall = abs(o.center_world[0] - 2.0) < 0.3
        near_box = np.linalg.norm(o.center_world[0:2] - [-1.0, 1.0]) < 0.4
        assert near_wall or near_box


def test_ground_only_gives_nothing_and_nan_is_ignored():
    rng = np.random.default_rng(2)
    ground = np.column_stack([rng.uniform(-3, 3, 2000), rng.uniform(-3, 3, 2000),
                              rng.normal(0.0, 0.01, 2000)])
    ground[::50] = np.nan
    assert detect_obstacles(ground, np.zeros(3), ObstacleMapParams()) == []


def test_far_points_dropped_and_memory_decays():
    rng = np.random.default_rng(3)
    params = ObstacleMapParams(max_range_m=3.0, memory_s=0.5)
    dut = ObstacleMap(params)
    box = _box(rng)
    far = box + np.array([10.0, 0.0, 0.0])
    obs = dut.update(0.0, np.vstack([box, far]), np.zeros(3))
    assert len(obs) >= 1 and _covered(box, obs).all()
    assert not _covered(far, obs).any()
    # seen again: replaced, not duplicated
    n = len(obs)
    assert len(dut.update(0.2, box, np.zeros(3))) == n
    # nothing seen for longer than the memory: forgotten
    assert dut.update(0.4, np.zeros((0, 3)), np.zeros(3)) != []
    assert dut.update(0.8, np.zeros((0, 3)), np.zeros(3)) == []
