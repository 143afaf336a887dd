"""Gait scheduler and foothold/swing planning."""

import numpy as np
import pytest

from cabletow.quadruped.footholds import FootholdParams, FootholdPlanner, swing_curve
from cabletow.quadruped.gait import GaitParams, GaitScheduler


def test_standing_is_all_stance():
    g = GaitScheduler()
    sched = g.contact_schedule(0.0, 0.02, 30)
    assert sched.shape == (30, 4) and sched.all()
    assert np.isnan(g.swing_schedule(0.0, 0.02, 30)).all()
    assert g.walk_factor(1.0) == 0.0


def test_trot_diagonal_pairs_and_duty():
    p = GaitParams(period_s=0.4, duty=0.6)
    g = GaitScheduler(p)
    g.start(1.0)
    ts = 1.0 + np.arange(2000) * p.period_s / 1000
    c = np.array([g.contact(t) for t in ts])
    np.testing.assert_array_equal(c[:, 0], c[:, 3])  # FR with RL
    np.testing.assert_array_equal(c[:, 1], c[:, 2])  # FL with RR
    assert abs(c[:, 0].mean() - p.duty) < 0.01
    assert c.sum(axis=1).min() >= 2  # never fewer than two feet down
    assert g.contact(1.0).all()  # starts with all feet down
    s = np.array([g.swing_phase(t) for t in ts])
    assert np.all((s[~c] >= 0) & (s[~c] < 1)) and np.isnan(s[c]).all()


def test_stop_at_cycle_end_with_all_feet_down():
    g = GaitScheduler(GaitParams(period_s=0.4))
    g.start(0.0)
    g.stop(0.55)
    assert g.trot_stop_s == pytest.approx(0.8)
    assert not g.contact(0.45).all()  # still trotting before the end of the cycle
    assert all(g.contact(t).all() for t in np.linspace(0.8, 2.0, 50))
    assert not g.is_trotting(0.9)
    g.start(1.0)
    assert g.is_trotting(1.05) and g.trot_start_s == 1.0


def test_walk_factor_ramps_after_trotting_in_place():
    g = GaitScheduler(GaitParams(period_s=0.4, in_place_cycles=1.0, ramp_cycles=1.0))
    g.start(0.0)
    assert g.walk_factor(0.39) == 0.0
    assert 0.0 < g.walk_factor(0.6) < 1.0
    assert g.walk_factor(0.81) == 1.0


@pytest.mark.parametrize("leg", range(4))
def test_swing_window_consistent_with_contact(leg):
    g = GaitScheduler()
    g.start(0.3)
    for t in np.linspace(0.0, 2.0, 97):
        lift, td = g.swing_window(t, leg)
        assert td - lift == pytest.approx(g.params.swing_s)
        assert td > t
        in_swing = not g.contact(t)[leg]
        assert (lift <= t) == in_swing or abs(lift - t) < 1e-9
        mid = 0.5 * (lift + td)
        assert not g.contact(mid)[leg]


def test_swing_curve_endpoints_apex_and_velocity():
    p0, p1 = np.array([0.0, 0.0, 0.02]), np.array([0.1, 0.05, 0.02])
    pos0, vel0 = swing_curve(p0, p1, 0.0, 0.16, 0.08)
    pos1, vel1 = swing_curve(p0, p1, 1.0, 0.16, 0.08)
    np.testing.assert_allclose(pos0, p0)
    np.testing.assert_allclose(pos1, p1)
    np.testing.assert_allclose(vel0, 0.0, atol=1e-12)
    np.testing.assert_allclose(vel1, 0.0, atol=1e-12)
    mid, _ = swing_curve(p0, p1, 0.5, 0.16, 0.08)
    assert mid[2] == pytest.approx(0.02 + 0.08)
    for s in (0.2, 0.5, 0.7):
        eps = 1e-6
        fd = (swing_curve(p0, p1, s + eps, 0.16, 0.08)[0] - swing_curve(p0, p1, s - eps, 0.16, 0.08)[0]) / (2 * eps * 0.16)
        np.testing.assert_allclose(swing_curve(p0, p1, s, 0.16, 0.08)[1], fd, atol=1e-6)


def _planner(height_fn=None):
    nominal = np.array([[0.19, -0.13, -0.26], [0.19, 0.13, -0.26], [-0.17, -0.13, -0.26], [-0.17, 0.13, -0.26]])
    pl = FootholdPlanner(FootholdParams(), nominal, height_fn)
    feet = np.column_stack([nominal[:, :2], np.full(4, 0.02)])
    pl.update(feet, np.ones(4, dtype=bool))
    return pl, feet


def test_footholds_standing_hold_feet():
    pl, feet = _planner()
    g = GaitScheduler()
    pos, vel = pl.plan(g, 0.0, 0.03, 10, np.array([0, 0, 0.28]), 0.0, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(pos, np.broadcast_to(feet, pos.shape))
    np.testing.assert_allclose(vel, 0.0)


def test_footholds_walking_step_forward_on_terrain():
    pl, feet = _planner(height_fn=lambda x, y: 0.05 if x > 0.15 else 0.0)
    g = GaitScheduler()
    g.start(0.0)
    t0 = 0.25  # FR/RL in swing
    v = np.array([0.4, 0.0, 0.0])
    pos, vel = pl.plan(g, t0, 0.02, 15, np.array([0, 0, 0.28]), 0.0, v, v)
    sw = ~g.contact_schedule(t0, 0.02, 15)
    assert sw[0, 0] and sw[0, 3]
    # the swing ends ahead of the lift-off point, at ground height + foot radius
    k_td = np.argmax(~sw[:, 0])
    assert pos[k_td, 0, 0] > feet[0, 0] + 0.05
    assert pos[k_td, 0, 2] == pytest.approx(0.05 + 0.02)  # FR lands on the block
    assert pos[k_td, 3, 2] == pytest.approx(0.02)  # RL on the floor
    # stance legs (FL, RR) hold their foothold with zero velocity
    np.testing.assert_allclose(pos[: k_td, 1], np.broadcast_to(feet[1], (k_td, 3)))
    np.testing.assert_allclose(vel[: k_td, 1], 0.0)
    # swing feet rise above the ground mid-swing
    assert np.max(pos[:k_td, 0, 2]) > 0.05
