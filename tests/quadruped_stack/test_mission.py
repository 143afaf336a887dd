"""The quadruped's tow mission: states, the moving reference point, the path around obstacles."""

from __future__ import annotations

import numpy as np

from cabletow import msgs
from cabletow.quadruped.mission import TowMission, TowMissionParams
from cabletow.types import Obstacle, PredictedTrajectory


def goal(phase: int = 1, x: float = 3.0) -> msgs.mission_goal_t:
    g = msgs.mission_goal_t()
    g.payload_goal, g.speed, g.formation_offset, g.phase = [x, 0.0, 0.0], 0.3, [1.5, 0.0, -1.45], phase
    return g


def hovering_at(p) -> PredictedTrajectory:
    return PredictedTrajectory(0.0, 1.0, np.tile(p, (100, 1)), np.zeros((100, 3)))


def test_waits_for_the_formation_then_tows_at_the_commanded_speed_and_stops():
    m = TowMission(TowMissionParams(formation_timeout_s=100.0))
    com = np.zeros(2)
    far = hovering_at([-3.0, 2.0, 0.5])
    for k in range(50):
        ref = m.update(0.03 * k, com, goal(), far, np.array([1.5, 0, -1.45]), 0.28)
    assert ref.state == "form_up" and np.allclose(ref.v_xy, 0.0)
    formed = hovering_at([-1.5, 0.0, 1.73])
    t, speeds = 1.5, []
    while m.state != "arrived" and t < 40:
        ref = m.update(t, com, goal(), formed, np.array([1.5, 0, -1.45]), 0.28)
        com = ref.p_xy.copy()  # a perfect follower
        speeds.append(float(np.linalg.norm(ref.v_xy)))
        t += 0.03
    assert m.state == "arrived"
    assert abs(max(speeds) - 0.3) < 1e-6
    assert np.allclose(com, [3.0 + m.params.payload_standoff_m, 0.0], atol=0.02)


def test_tows_only_once_the_quadrotor_is_in_formation_or_as_close_as_it_gets():
    """Within formation_tolerance_m: formed. A quadrotor further off but still closing in (its
    predicted trajectory ends nearer the spot) is waited for; one that has settled short of
    the spot (its prediction no longer moves: sagging under the load) is taken as formed."""
    spot = np.array([-1.5, 0.0, 1.73])   # CoM (0, 0, 0.28) - p^d
    p_d = np.array([1.5, 0, -1.45])

    def state_after(traj):
        m = TowMission(TowMissionParams(formation_timeout_s=100.0))
        for k in range(10):
            ref = m.update(0.03 * k, np.zeros(2), goal(), traj, p_d, 0.28)
        return ref.state

    closing_in = np.linspace(spot + [0.0, 0.2, 0.0], spot, 100)   # 0.2 m off, arriving
    assert state_after(PredictedTrajectory(0.0, 1.0, closing_in, np.zeros((100, 3)))) == "form_up"
    assert state_after(hovering_at(spot + [0.0, 0.2, 0.0])) == "tow"        # settled 0.2 m off
    assert state_after(hovering_at(spot + [0.0, 0.0, -0.04])) == "tow"      # within tolerance
    assert state_after(hovering_at(spot + [0.0, 0.5, 0.0])) == "form_up"    # settled, too far


def test_reference_waits_for_a_robot_that_falls_behind():
    m = TowMission(TowMissionParams(formation_timeout_s=0.0))
    stuck = np.zeros(2)
    for k in range(400):
        ref = m.update(0.03 * k, stuck, goal(), None, None, 0.28)
    # it brakes at the acceleration limit once max_lead_m ahead, then waits
    braking = 0.3 ** 2 / (2 * m.params.accel_m_s2)
    assert np.linalg.norm(ref.p_xy - stuck) <= m.params.max_lead_m + braking + 0.01
    assert np.allclose(ref.v_xy, 0.0)


def test_phase_2_stops_a_tow():
    m = TowMission(TowMissionParams(formation_timeout_s=0.0))
    for k in range(100):
        ref = m.update(0.03 * k, np.zeros(2) + [0.3 * 0.03 * k, 0], goal(), None, None, 0.28)
    assert ref.state == "tow"
    ref = m.update(3.0, ref.p_xy, goal(phase=2), None, None, 0.28)
    assert ref.state == "arrived" and np.allclose(ref.v_xy, 0.0)


def test_path_passes_a_wall_on_one_side_and_ends_straight():
    m = TowMission()
    wall = [Obstacle(np.array([1.4, y, 0.5]), 0.19) for y in (-0.01, 0.35, 0.71)]
    start = np.array([0.0, 0.0])
    target = m.target_xy(np.array([2.85, 0.0]), start)
    path = m.plan_path(start, target, wall)
    # densely sampled, the path keeps the clearance from every circle
    pts = np.concatenate([np.linspace(a, b, 50) for a, b in zip(path, path[1:])])
    for ob in wall:
        gap = np.linalg.norm(pts - ob.center_world[:2], axis=1) - ob.radius_m
        assert gap.min() >= m.params.obstacle_clearance_m - 1e-6
    assert np.all(pts[:, 1] <= 1e-9)  # one side only (the nearer one: right, -y)
    # the last stretch lies on the start-target line and is longer than the payload's standoff
    assert abs(path[-2][1]) < 1e-9 and np.linalg.norm(path[-1] - path[-2]) >= m.params.payload_standoff_m
    assert np.allclose(m.plan_path(start, target, []), [start, target])


def test_gait_resumes_a_trot_in_progress_from_the_contacts():
    from cabletow.quadruped.gait import GaitScheduler
    g = GaitScheduler()
    swing_fr_rl = np.array([False, True, True, False])
    assert g.resume(5.0, swing_fr_rl)
    assert np.array_equal(g.contact(5.0), swing_fr_rl) and g.walk_factor(5.0) == 1.0
    assert np.allclose(g.swing_phase(5.0)[[0, 3]], 0.5)  # mid-swing
    g2 = GaitScheduler()
    assert g2.resume(5.0, ~swing_fr_rl) and np.array_equal(g2.contact(5.0), ~swing_fr_rl)
    assert not GaitScheduler().resume(5.0, np.ones(4, bool))
    assert not GaitScheduler().resume(5.0, np.array([False, False, True, True]))  # not a trot's
