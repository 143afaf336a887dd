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


def test_the_quadrotor_accelerometer_reads_the_true_specific_force() -> None:
    """Plant.quadrotor_specific_force (what the sim plant hands the PX4 emulator's HIGHRES_IMU):
    ~g at rest on the floor, thrust / m in free flight (more than g while climbing), the
    cable's pull included once it is taut."""
    from cabletow.models.quadrotor import DEFAULT, GRAVITY_M_S2
    from cabletow.sim import scenarios as S
    plant = Plant(seed=0)
    for _ in range(300):
        plant.step(1)
    f = plant.quadrotor_specific_force()
    assert np.allclose(f[:2], 0.0, atol=1e-6) and abs(f[2] - GRAVITY_M_S2) < 0.05
    payload = plant.ground_truth().payload.p_world
    plant.set_quadrotor_pose(payload + np.array([0.0, 0.0, 0.6]))
    thrust = 1.3 * DEFAULT.mass_kg * GRAVITY_M_S2
    for _ in range(200):
        plant.apply_quadrotor_wrench(thrust, np.zeros(3))
        plant.step(1)
    f = plant.quadrotor_specific_force()
    # thrust / m, less the air drag of the climb (the plant's wind model at zero wind)
    assert abs(f[2] - thrust / DEFAULT.mass_kg) < 0.01 * thrust / DEFAULT.mass_kg and f[2] > 1.25 * GRAVITY_M_S2
    assert plant.quadrotor_truth().v_world[2] > 0.5  # climbing
    while plant.ground_truth().cable_quadrotor.tension_n == 0.0 and plant.time < 3.0:
        plant.apply_quadrotor_wrench(thrust, np.zeros(3))
        plant.step(1)
    for _ in range(20):
        plant.apply_quadrotor_wrench(thrust, np.zeros(3))
        plant.step(1)
    pull = plant.ground_truth().cable_quadrotor.tension_n
    assert pull > 0.0 and plant.quadrotor_specific_force()[2] < thrust / DEFAULT.mass_kg - 0.1  # the cable holds it back
    assert S.px4_emulator_params(S.scenario("indoor")).thrust_error == 0.08  # motors 8 % short by default
    exact = S.apply_overrides(S.scenario("indoor"), {"px4.thrust_error": "0"})
    assert S.px4_emulator_params(exact).thrust_error == 0.0
