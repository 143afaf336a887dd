"""The sim plant: the MuJoCo world (:mod:`cabletow.sim.world`) stepped with the robots'
low-level interfaces, sensors, disturbances and ground truth (:class:`Plant`).

Files: :mod:`.plant` (the :class:`Plant` class), :mod:`.params` (its parameters),
:mod:`.actuators` (A1 motor drivers, cables), :mod:`.sensors` (MCU sensors, lidar odometry,
point clouds), :mod:`.disturbances` (pushes, wind, added mass), :mod:`.truth` (ground truth,
failure detection), :mod:`.bench` (step timing, MuJoCo vs pinocchio check).
"""

from cabletow.sim.plant.actuators import cable_tension, motor_torque, stand_hold_command
from cabletow.sim.plant.bench import bench_sim_step, mass_inertia_agreement
from cabletow.sim.plant.params import (DisturbanceParams, LidarParams, LowLevelParams,
                                       PlantParams, Push, TruthParams, WindParams)
from cabletow.sim.plant.plant import Plant
from cabletow.sim.plant.truth import GroundTruth, cable_truth

__all__ = [
    "DisturbanceParams", "GroundTruth", "LidarParams", "LowLevelParams", "Plant", "PlantParams",
    "Push", "TruthParams", "WindParams", "bench_sim_step", "cable_tension", "cable_truth",
    "mass_inertia_agreement", "motor_torque", "stand_hold_command",
]
