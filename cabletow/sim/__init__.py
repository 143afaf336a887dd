"""MuJoCo sim plant: world building (:mod:`.world`), physics/low-level interfaces/sensors/ground
truth (:mod:`.plant`) and mission scenarios (:mod:`.scenarios`). Pure: no LCM, no clock."""

from cabletow.sim.plant import GroundTruth, Plant, PlantParams
from cabletow.sim.scenarios import Scenario, apply_overrides, plant_params, scenario, to_dict
from cabletow.sim.world import WorldParams, mix

__all__ = ["GroundTruth", "Plant", "PlantParams", "Scenario", "WorldParams", "apply_overrides",
           "mix", "plant_params", "scenario", "to_dict"]
