"""Round trips of the codec functions the quadrotor stack added (mission goal, observer, command meta)."""

from __future__ import annotations

import numpy as np

from cabletow import codec, msgs
from cabletow.quadrotor.observer import ObserverEstimate
from cabletow.runtime import wire
from cabletow.types import MissionGoal, QuadrotorCommand


def through_wire(m):
    return wire.decode(wire.encode(m), type(m))


def test_mission_goal_round_trip():
    g = MissionGoal(1.5, np.array([2.85, 0.0, 0.0]), 0.3, np.array([0.6, 0.0, -1.4]), 1.4, 2)
    back = codec.mission_goal_from_msg(through_wire(codec.mission_goal_to_msg(g)))
    assert back.t == g.t and back.phase == 2 and back.speed_m_s == 0.3 and back.quadrotor_height_m == 1.4
    assert np.array_equal(back.payload_goal_world, g.payload_goal_world)
    assert np.array_equal(back.formation_offset_world, g.formation_offset_world)


def test_observer_estimate_round_trip():
    e = ObserverEstimate(0.25, np.array([0.1, 0.0, -0.1]), np.array([0.0, 0.5, -8.2]), np.array([1.0, 2.0, 3.0]),
                         np.array([0.0, 0.0, 0.1]), False)
    m = through_wire(codec.quadrotor_observer_to_msg(e, enabled=True))
    assert isinstance(m, msgs.quadrotor_observer_t) and m.enabled and not m.valid
    back = codec.quadrotor_observer_from_msg(m)
    assert back.t == e.t and back.valid is False
    for name in ("tau_1", "tau_2", "p_hat", "v_hat"):
        assert np.array_equal(getattr(back, name), getattr(e, name))


def test_command_request_and_source():
    m = through_wire(codec.quadrotor_command_to_msg(QuadrotorCommand(0.01, 9.81, np.zeros(3)), request=2, source=1))
    assert codec.quadrotor_command_meta_from_msg(m) == (2, 1)
