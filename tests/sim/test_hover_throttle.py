"""The MuJoCo quadrotor holds altitude at the PX4 emulator's calibrated hover throttle."""

import numpy as np

from cabletow.sim.plant import Plant
from cabletow.sim.px4_emulator import Px4Logic
from cabletow.sim.px4_emulator_params import Px4EmulatorParams


def climb_after(throttle: float, seconds: float = 1.0) -> float:
    plant = Plant(seed=0)
    payload = plant.ground_truth().payload.p_world
    start = payload + np.array([0.0, 0.0, 0.6])  # above the payload, cable (1.5 m) slack
    plant.set_quadrotor_pose(start)
    logic = Px4Logic(Px4EmulatorParams())
    thrust = logic.throttle_to_thrust_n(throttle)
    for _ in range(int(seconds / plant.timestep_s)):
        plant.apply_quadrotor_wrench(thrust, np.zeros(3))
        plant.step(1)
    assert plant.ground_truth().cable_quadrotor.tension_n == 0.0
    return float(plant.quadrotor_truth().p_world[2] - start[2])


def test_hover_throttle_holds_altitude_and_more_climbs() -> None:
    hover = Px4EmulatorParams().hover_throttle
    assert abs(climb_after(hover)) < 0.01       # 1 s at hover throttle: < 1 cm drift
    assert climb_after(hover + 0.1, 0.5) > 0.2  # more throttle climbs
    assert climb_after(hover - 0.1, 0.3) < -0.1  # less sinks
