"""The mission's verdict and phases, tilt after the first settling, and the report's plots
only for what happened, on axes a spike does not set."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cabletow import summary as S  # noqa: E402
from cabletow import verdict as V  # noqa: E402
from cabletow.report import Skip, _robust_ylim, plot_pushes  # noqa: E402
from tests.replay.golden import DATA  # noqa: E402


@pytest.fixture(scope="module")
def takeoff():
    d = S.collect(str(DATA / "full_stack_takeoff.mcap"))
    return d, S.compute(d)


def test_a_run_cut_short_at_take_off_is_no_success(takeoff) -> None:
    """`completed` once meant "reached --duration": a short run said yes with the payload 4 m
    from its goal. The verdict says what is missing."""
    _, s = takeoff
    assert s["mission.succeeded"] is False
    assert "payload not within 0.3 m of its goal" in s["mission.failures"]
    assert "the quadrotor had not landed" in s["mission.failures"]
    assert s["mission.phases"]["takeoff"]["start_s"] == pytest.approx(2.21, abs=0.02)  # motors 8 % short: lift-off later
    assert s["mission.phases"]["landing"] == {"start_s": None, "end_s": None}


def test_tilt_is_measured_after_the_first_settling(takeoff) -> None:
    d, s = takeoff
    tilt = S.tilt_deg(d.gt["quadruped.quat"])
    assert 0.2 < s["quadruped.settled_at_s"] < 1.0
    assert tilt.max() > s["quadruped.max_tilt_deg"]  # the drop onto the feet is left out
    assert s["quadruped.max_tilt_deg"] == pytest.approx(tilt[d.gt["t"] >= s["quadruped.settled_at_s"]].max())


def test_phases_of_a_whole_mission() -> None:
    t = np.arange(0, 40, 0.01)
    z = np.interp(t, [0, 2, 5, 25, 27, 30, 40], [0.03, 0.03, 1.7, 1.7, 1.7, 0.03, 0.03])
    x = np.interp(t, [0, 5, 7, 40], [0.0, 0.0, 1.0, 1.0])
    p = np.c_[x, np.zeros_like(t), z]
    phases = {ph.name: ph for ph in V.mission_phases(t, p, 8.0, 24.0)}
    assert phases["takeoff"].start_s == pytest.approx(2.0 + 0.05 / (1.67 / 3), abs=0.02)
    assert phases["takeoff"].end_s == pytest.approx(5.0 + 0.05 / 0.5, abs=0.02)
    assert (phases["form_up"].start_s, phases["form_up"].end_s) == (phases["takeoff"].end_s, 8.0)
    assert phases["landing"].start_s == pytest.approx(27 + 0.1 / (1.67 / 3), abs=0.02)
    assert phases["landing"].end_s == pytest.approx(30.0, abs=0.02)  # still on the floor from then on
    ok, why = V.succeeded(completed=True, fell=False, crashed=False, payload_error_m=0.05,
                          quadruped_stopped=True, landed=True)
    assert ok and why == []
    ok, why = V.succeeded(completed=True, fell=False, crashed=False, payload_error_m=0.5,
                          quadruped_stopped=False, landed=True)
    assert not ok and why == ["payload not within 0.3 m of its goal", "the quadruped had not stopped"]


def test_no_push_plot_without_pushes(takeoff, tmp_path) -> None:
    d, _ = takeoff
    with pytest.raises(Skip, match="no pushes in this run"):
        plot_pushes(d, tmp_path / "p.png")


def test_one_spike_does_not_set_the_axis() -> None:
    """The tow's first jerk (-54 N for a few ms) once set the observer plot's scale."""
    y = np.sin(np.linspace(0, 20, 4000)) * 3.0
    y[2000:2004] = -54.0
    fig, ax = plt.subplots()
    ax.plot(y)
    _robust_ylim(ax, y)
    lo, hi = ax.get_ylim()
    plt.close(fig)
    assert -4.5 < lo < -3.0 and 3.0 < hi < 4.5


def test_each_scenario_is_held_to_its_own_bounds() -> None:
    def bounds(summary: dict) -> dict:
        return {c.key: c.value for c in V.scenario_checks(summary)}

    indoor = bounds({"scenario": "indoor", "obstacles": 0})
    assert indoor["quadrotor.formation_rms_m"] == 0.25 and indoor["quadruped.max_tilt_deg"] == 10.0
    assert "min_obstacle_clearance_m" not in indoor
    outdoor = bounds({"scenario": "outdoor", "obstacles": 0})
    assert outdoor["quadrotor.formation_rms_m"] == 0.35 and outdoor["quadruped.track_rms_m"] == 0.15
    assert bounds({"scenario": "push"})["quadruped.max_tilt_deg"] == 25.0
    assert bounds({"scenario": "terrain"})["quadruped.max_tilt_deg"] == 15.0
    assert bounds({"scenario": "payload"})["quadruped.track_rms_m"] == 0.15
    obstacle = bounds({"scenario": "obstacle", "obstacles": 1})
    assert obstacle["min_obstacle_clearance_m"] == 0.05 and obstacle["quadrotor.formation_reachable_rms_m"] == 0.25
    for scenario, passes in (("push", True), ("indoor", False)):
        tilted = {"scenario": scenario, "quadruped.max_tilt_deg": 12.0}
        check = next(c for c in V.scenario_checks(tilted) if c.key == "quadruped.max_tilt_deg")
        assert check.holds(tilted)[0] is passes, scenario


def test_with_obstacles_the_formation_line_holds_where_the_point_is_reachable() -> None:
    """obstacle's formation point runs through the wall's r_2 margin, where (10d) keeps the
    quadrotor out: the formation line is on the RMS over the other samples, the same bound."""
    summary = {"scenario": "obstacle", "obstacles": 1, "quadrotor.formation_rms_m": 0.254,
               "quadrotor.formation_reachable_rms_m": 0.133}
    checks = {c.key: c for c in V.scenario_checks(summary)}
    assert "quadrotor.formation_rms_m" not in checks
    assert checks["quadrotor.formation_reachable_rms_m"].holds(summary) == (True, "")
    assert not checks["quadrotor.formation_reachable_rms_m"].holds(
        {**summary, "quadrotor.formation_reachable_rms_m": 0.26})[0]
    # a scenario's own bound carries over to the reachable figure; no obstacles, no change
    outdoor = {c.key: c.value for c in V.scenario_checks({"scenario": "outdoor", "obstacles": 2})}
    assert outdoor["quadrotor.formation_reachable_rms_m"] == 0.35 and "quadrotor.formation_rms_m" not in outdoor
    indoor = {"scenario": "indoor", "obstacles": 0, "quadrotor.formation_rms_m": 0.254,
              "quadrotor.formation_reachable_rms_m": 0.133}
    check = next(c for c in V.scenario_checks(indoor) if c.key.startswith("quadrotor.formation"))
    assert check.key == "quadrotor.formation_rms_m" and not check.holds(indoor)[0]
