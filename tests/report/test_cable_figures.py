"""The cables' figures in the summary: stretch, taut fraction, and cables through obstacles."""

from __future__ import annotations

import numpy as np

from cabletow import summary as S

WALL = {"center": [1.5, 0.35], "size": [0.2, 1.0, 0.6]}


def test_segments_through_a_box_standing_on_the_floor() -> None:
    a = np.array([[1.0, 0.35, 0.3], [1.0, 0.35, 0.3], [1.0, 0.35, 0.9], [1.0, 2.0, 0.3], [1.0, 0.35, 0.3]])
    b = np.array([[2.0, 0.35, 0.3], [1.3, 0.35, 0.3], [2.0, 0.35, 0.9], [2.0, 2.0, 0.3], [2.0, 0.35, 0.8]])
    # through; ends short of it; over it; beside it; rising through its top corner region
    assert S.segments_hit_box(a, b, WALL["center"], WALL["size"]).tolist() == [True, False, False, False, True]


def test_cable_figures_count_crossing_episodes_stretch_and_taut_time() -> None:
    t = np.arange(0.0, 1.0, 0.01)
    n = t.size
    quadruped = np.tile([2.0, 0.35, 0.3], (n, 1))
    payload = np.tile([2.5, 0.35, 0.1], (n, 1))
    payload[20:30] = [1.0, 0.35, 0.1]                      # two stretches with the payload behind the wall
    payload[60:65] = [1.0, 0.35, 0.1]
    gt = {"t": t, "quadruped.p": quadruped, "quadrotor.p": np.tile([2.0, 0.35, 1.5], (n, 1)), "payload.p": payload,
          "cable.quadruped.stretch": np.where(t > 0.5, 0.004, -0.2), "cable.quadrotor.stretch": np.full(n, np.nan),
          "cable.quadruped.taut": (t > 0.5).astype(float), "cable.quadrotor.taut": np.ones(n)}
    d = S.LogData(path="", metadata={}, run={}, scenario=None, scenario_name="indoor", duration_s=1.0,
                  gt=gt, obstacles=[WALL])
    out = S.cable_figures(d, np.ones(n, dtype=bool))
    assert out["cable.obstacle_crossings"] == 2 and abs(out["cable.obstacle_crossing_s"] - 0.15) < 1e-9
    assert out["cable.quadruped.max_stretch_m"] == 0.004 and out["cable.quadrotor.max_stretch_m"] is None
    assert abs(out["cable.quadruped.taut_fraction"] - 0.49) < 1e-9 and out["cable.quadrotor.taut_fraction"] == 1.0
