"""The formation figure over only the samples whose formation point (10d) lets the quadrotor
reach: a point passing through one obstacle's r_2 margin, whose time there and RMS are known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cabletow.quadrotor.mpc import QuadrotorMpcParams
from cabletow.summary import LogData
from cabletow.summary.tracking import obstacle_r2_m, quadrotor_figures, tow_window

PD = [1.5, 0.0, -1.2]
"""p^d: the formation point 1.5 m behind and 1.2 m above the CoM."""
BOX = {"center": [0.0, 0.5], "size": [0.2, 0.2, 1.0]}
"""Footprint x in [-0.1, 0.1], y in [0.4, 0.6]; 1 m tall, below the formation point's 1.5 m."""
R2_M = 0.5
"""The run's r_2: the point at y = 0 is within it where hypot(|x| - 0.1, 0.4) < 0.5, |x| < 0.4."""
INSIDE_S = 0.8
"""x = t - 5 + 0.005 at 1 m/s: the 80 samples x = -0.395 ... 0.395 are within r_2."""


def _run(obstacles: list[dict], params: dict | None) -> LogData:
    """Ground truth at 100 Hz for 10 s, no plans (the tow is the whole run): the formation point
    runs along y = 0 at 1 m/s past the box; the quadrotor 0.3 m off it (sideways) within r_2,
    0.1 m behind it elsewhere."""
    t = np.round(np.arange(1001) * 0.01, 9)
    point = np.c_[t - 5.0 + 0.005, np.zeros_like(t), np.full_like(t, 1.5)]
    near = np.abs(point[:, 0]) < 0.4
    quadrotor = point + np.where(near[:, None], [0.0, -0.3, 0.0], [-0.1, 0.0, 0.0])
    gt = {"t": t, "quadruped_com.p": point + PD, "quadrotor.p": quadrotor, "quadrotor_crashed": np.zeros_like(t)}
    meta = {"cabletow.params": {"quadrotor_mpc": json.dumps(params)}} if params is not None else {}
    return LogData(path="", metadata=meta, run={}, scenario={"formation": {"offset": PD}},
                   scenario_name="obstacle", duration_s=10.0, gt=gt, obstacles=obstacles)


def test_the_point_within_r2_of_an_obstacle_is_left_out() -> None:
    d = _run([BOX], {"mpc": {"obstacle_r2_m": R2_M}})
    s = quadrotor_figures(d, tow_window(d))
    assert s["quadrotor.formation_unreachable_s"] == pytest.approx(INSIDE_S, abs=1e-9)
    assert s["quadrotor.formation_reachable_rms_m"] == pytest.approx(0.1, abs=1e-12)
    # the whole tow's RMS keeps the 0.3 m of the 80 samples within r_2
    assert s["quadrotor.formation_rms_m"] == pytest.approx(np.sqrt((80 * 0.09 + 921 * 0.01) / 1001), abs=1e-12)


def test_r2_is_the_runs_else_the_default() -> None:
    """The run's r_2 decides (the point never comes closer than 0.4 m to the box: a smaller r_2
    leaves it reachable throughout)."""
    assert obstacle_r2_m(_run([BOX], {"mpc": {"obstacle_r2_m": R2_M}})) == R2_M
    default = QuadrotorMpcParams().obstacle_r2_m
    for d in (_run([BOX], None), _run([BOX], {"model": {"mass_kg": 1.8}})):   # no record, no mpc in it
        assert obstacle_r2_m(d) == default
    d = _run([BOX], {"mpc": {"obstacle_r2_m": 0.3}})
    s = quadrotor_figures(d, tow_window(d))
    assert s["quadrotor.formation_unreachable_s"] == 0.0
    assert s["quadrotor.formation_reachable_rms_m"] == s["quadrotor.formation_rms_m"]


def test_without_obstacles_the_reachable_rms_is_the_formation_rms() -> None:
    d = _run([], {"mpc": {"obstacle_r2_m": R2_M}})
    s = quadrotor_figures(d, tow_window(d))
    assert s["quadrotor.formation_reachable_rms_m"] == s["quadrotor.formation_rms_m"] > 0.1
    assert s["quadrotor.formation_unreachable_s"] == 0.0


def test_no_truth_no_figures() -> None:
    d = LogData(path="", metadata={}, run={}, scenario=None, scenario_name=None, duration_s=None,
                obstacles=[BOX])
    s = quadrotor_figures(d, tow_window(d))
    assert s["quadrotor.formation_reachable_rms_m"] is None and s["quadrotor.formation_unreachable_s"] is None
