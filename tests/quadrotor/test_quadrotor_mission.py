import numpy as np

from cabletow.quadrotor.mission import MissionStateMachine, Phase, ReferenceMode, build_reference
from cabletow.types import PredictedTrajectory, QuadrotorState


def _s(t, z, armed=True, offboard=True, landed=False, v=0.0):
    return QuadrotorState(t, np.array([1.0, 2.0, z]), np.array([0.0, 0.0, v]), np.array([1.0, 0, 0, 0]),
                          np.zeros(3), armed, offboard, landed)


def test_full_mission_sequence():
    dut = MissionStateMachine()
    out = dut.step(0.0, _s(0.0, 0.0, False, False, True), start=False, mission_done=False)
    assert out.phase == Phase.IDLE and not out.request_arm and out.reference == ReferenceMode.NONE
    out = dut.step(0.1, _s(0.1, 0.0, False, False, True), start=True, mission_done=False)
    assert out.phase == Phase.IDLE and out.request_arm and out.request_offboard
    out = dut.step(0.2, _s(0.2, 0.0, True, True, True), start=True, mission_done=False)
    assert out.phase == Phase.TAKEOFF and out.reference == ReferenceMode.GOTO
    assert np.allclose(out.target_position, [1.0, 2.0, 1.2])
    ref, _ = build_reference(out, 1.2, _s(1.2, 0.5), 0.05, 20, None, np.zeros(3))
    assert np.isclose(ref.p[0, 2], 0.5)  # 0.5 m/s for 1 s
    out = dut.step(3.0, _s(3.0, 1.15), start=True, mission_done=False)
    assert out.phase == Phase.FOLLOW and out.reference == ReferenceMode.FORMATION
    traj = PredictedTrajectory(3.0, 0.05, np.zeros((21, 3)), np.zeros((21, 3)))
    ref, used = build_reference(out, 3.0, _s(3.0, 1.15), 0.05, 20, traj, np.array([0.0, 0.0, -1.0]))
    assert used and np.allclose(ref.p, [0.0, 0.0, 1.0], atol=1e-9)
    out = dut.step(10.0, _s(10.0, 1.0), start=True, mission_done=True)
    assert out.phase == Phase.LAND and np.isclose(out.target_position[2], 0.0)
    out = dut.step(14.0, _s(14.0, 0.03), start=True, mission_done=True)
    assert out.phase == Phase.LANDED and out.request_land and not out.request_arm
    ref, _ = build_reference(out, 14.0, _s(14.0, 0.03), 0.05, 20, None, np.zeros(3))
    assert ref is None


def test_failsafe_disarm_in_flight_goes_landed():
    dut = MissionStateMachine()
    dut.step(0.0, _s(0.0, 0.0), start=True, mission_done=False)
    assert dut.phase == Phase.TAKEOFF
    out = dut.step(0.5, _s(0.5, 0.3, armed=True, offboard=False), start=True, mission_done=False)
    assert out.phase == Phase.LANDED
    out = dut.step(0.6, _s(0.6, 0.3), start=True, mission_done=False)
    assert out.phase == Phase.LANDED  # never re-arms by itself


def test_takeoff_waits_until_reached():
    dut = MissionStateMachine()
    dut.step(0.0, _s(0.0, 0.0), start=True, mission_done=False)
    out = dut.step(1.0, _s(1.0, 1.15, v=0.5), start=True, mission_done=False)  # too fast
    assert out.phase == Phase.TAKEOFF
    out = dut.step(1.0, _s(1.0, np.nan), start=True, mission_done=False)
    assert out.phase == Phase.TAKEOFF
