"""The quadruped's tow mission: the standoff from the tether's geometry, states, the moving
reference point, the path around obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cabletow import msgs, nodes
from cabletow.models import a1
from cabletow.quadruped.mission import TowMission, TowMissionParams, payload_standoff_m
from cabletow.types import Obstacle, PredictedTrajectory

TOW_SITE_FROM_COM = np.array([-0.124, 0.0, 0.077])
"""The A1's tow site relative to its standing CoM, body frame [m] (rounded)."""
COM_HEIGHT = 0.28


def mission(params: TowMissionParams = TowMissionParams()) -> TowMission:
    return TowMission(params, TOW_SITE_FROM_COM, COM_HEIGHT)


def goal(phase: int = 1, x: float = 3.0) -> msgs.mission_goal_t:
    g = msgs.mission_goal_t()
    g.payload_goal, g.speed, g.formation_offset, g.phase = [x, 0.0, 0.0], 0.3, [1.5, 0.0, -1.45], phase
    return g


def hovering_at(p) -> PredictedTrajectory:
    return PredictedTrajectory(0.0, 1.0, np.tile(p, (100, 1)), np.zeros((100, 3)))


@pytest.mark.parametrize("length,expected", [(1.0, 1.2404), (1.2, 1.4462)])
def test_the_standoff_is_the_taut_tethers_reach_from_the_quadrupeds_own_geometry(length, expected):
    """The node's mission: the A1's tow site 0.124 m behind and 0.077 m above its standing CoM
    (held 0.28 m up), the hook 0.10 m up, 0.15 m ahead of the payload's centre: dz = 0.257 m,
    standoff = 0.124 + sqrt(L^2 - dz^2) + 0.15 (the 1.2 m declared before fitted L = 1.0 m only,
    and left the payload 0.04 m short)."""
    dut = nodes.build("quadruped_mpc", {"mission": {"tether_length_m": length}}).mission
    assert dut.standoff_m == pytest.approx(expected, abs=5e-4)
    dz = COM_HEIGHT + TOW_SITE_FROM_COM[2] - dut.params.payload_hook_height_m
    assert dut.standoff_m == pytest.approx(0.124 + math.sqrt(length**2 - dz**2) + 0.15, abs=2e-3)


def test_the_standoffs_sensitivity_to_the_guessed_hook_height_is_small():
    base = TowMissionParams()
    dh = 1e-4
    higher = payload_standoff_m(TowMissionParams(payload_hook_height_m=base.payload_hook_height_m + dh),
                                TOW_SITE_FROM_COM, COM_HEIGHT)
    slope = (higher - payload_standoff_m(base, TOW_SITE_FROM_COM, COM_HEIGHT)) / dh
    assert 0.26 < slope < 0.27  # dz / sqrt(L^2 - dz^2) = 0.257 / 0.966 = 0.266, as its doc says
    ahead = TowMissionParams(payload_hook_ahead_m=base.payload_hook_ahead_m + dh)
    assert payload_standoff_m(ahead, TOW_SITE_FROM_COM, COM_HEIGHT) - payload_standoff_m(
        base, TOW_SITE_FROM_COM, COM_HEIGHT) == pytest.approx(dh)


def test_a_tether_too_short_to_reach_the_hook_is_refused_when_the_mission_is_built():
    with pytest.raises(ValueError, match="cannot reach"):
        mission(TowMissionParams(tether_length_m=0.3, payload_hook_height_m=0.0))  # dz = 0.357 m


def test_the_robots_tether_and_tow_site_are_the_sims_and_its_payload_guess_the_sims_payload():
    from cabletow.sim import world as W
    w, prm = W.WorldParams(), TowMissionParams()
    assert w.cable.quadruped_length_m == prm.tether_length_m
    assert w.trunk_tow_site_m == a1.TOW_SITE_TRUNK_M
    hx, _, hz = (0.5 * s for s in w.payload.size_m)  # the hook: front face, mid-height
    assert (prm.payload_hook_ahead_m, prm.payload_hook_height_m) == pytest.approx((hx, hz))


def test_waits_for_the_formation_then_tows_at_the_commanded_speed_and_stops():
    m = mission(TowMissionParams(formation_timeout_s=100.0))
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
    assert np.allclose(com, [3.0 + m.standoff_m, 0.0], atol=0.02)


def test_tows_only_once_the_quadrotor_is_in_formation_or_as_close_as_it_gets():
    """Within formation_tolerance_m: formed. A quadrotor further off but still closing in (its
    predicted trajectory ends nearer the spot) is waited for; one that has settled short of
    the spot (its prediction no longer moves: sagging under the load) is taken as formed."""
    spot = np.array([-1.5, 0.0, 1.73])   # CoM (0, 0, 0.28) - p^d
    p_d = np.array([1.5, 0, -1.45])

    def state_after(traj):
        m = mission(TowMissionParams(formation_timeout_s=100.0))
        for k in range(10):
            ref = m.update(0.03 * k, np.zeros(2), goal(), traj, p_d, 0.28)
        return ref.state

    closing_in = np.linspace(spot + [0.0, 0.2, 0.0], spot, 100)   # 0.2 m off, arriving
    assert state_after(PredictedTrajectory(0.0, 1.0, closing_in, np.zeros((100, 3)))) == "form_up"
    assert state_after(hovering_at(spot + [0.0, 0.2, 0.0])) == "tow"        # settled 0.2 m off
    assert state_after(hovering_at(spot + [0.0, 0.0, -0.04])) == "tow"      # within tolerance
    assert state_after(hovering_at(spot + [0.0, 0.5, 0.0])) == "form_up"    # settled, too far


def test_reference_waits_for_a_robot_that_falls_behind():
    m = mission(TowMissionParams(formation_timeout_s=0.0))
    stuck = np.zeros(2)
    for k in range(400):
        ref = m.update(0.03 * k, stuck, goal(), None, None, 0.28)
    # it brakes at the acceleration limit once max_lead_m ahead, then waits
    braking = 0.3 ** 2 / (2 * m.params.accel_m_s2)
    assert np.linalg.norm(ref.p_xy - stuck) <= m.params.max_lead_m + braking + 0.01
    assert np.allclose(ref.v_xy, 0.0)


def test_phase_2_stops_a_tow():
    m = mission(TowMissionParams(formation_timeout_s=0.0))
    for k in range(100):
        ref = m.update(0.03 * k, np.zeros(2) + [0.3 * 0.03 * k, 0], goal(), None, None, 0.28)
    assert ref.state == "tow"
    ref = m.update(3.0, ref.p_xy, goal(phase=2), None, None, 0.28)
    assert ref.state == "arrived" and np.allclose(ref.v_xy, 0.0)


def test_path_passes_a_wall_on_one_side_and_ends_straight():
    m = mission()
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
    assert abs(path[-2][1]) < 1e-9 and np.linalg.norm(path[-1] - path[-2]) >= m.standoff_m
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
