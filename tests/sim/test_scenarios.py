"""Scenarios: every one builds; overrides parse by type and reject unknown keys."""

import json
import math

import numpy as np
import pytest

from cabletow.sim import plant as P
from cabletow.sim import scenarios as S

REQUIRED = ["payload.mass", "payload.friction", "payload.added_mass", "payload.added_at", "goal.x",
            "goal.y", "cable.quadruped.length", "cable.quadrotor.length", "formation.offset",
            "obstacle.x", "obstacle.y", "push.force", "wind.speed", "terrain.block_height",
            "cable.model", "quadruped.interface"]


@pytest.mark.parametrize("name", S.SCENARIO_NAMES)
def test_every_scenario_builds_and_steps(name):
    s = S.scenario(name)
    assert s.name == name
    x0, y0 = S.payload_start_xy(s)
    assert math.isclose(s.goal.x - x0, 4.0) and s.goal.y == y0
    dut = P.Plant(S.plant_params(s), s.seed)
    dut.step(5)
    gt = dut.ground_truth()
    assert np.all(np.isfinite(gt.quadruped_trunk.p_world))
    json.dumps(S.to_dict(s))


def test_scenario_contents():
    assert S.scenario("push").push.force == 40.0 and len(S.scenario("push").push.times) >= 3
    assert S.scenario("terrain").world.terrain == "blocks"
    assert S.scenario("terrain").terrain.block_height == 0.04
    assert S.scenario("obstacle").obstacle.enabled
    assert S.scenario("payload").payload.added_mass == pytest.approx(2.0)
    o = S.scenario("outdoor")
    assert o.wind.speed > 0 and len(o.world.friction_patches) > 0
    with pytest.raises(ValueError, match="valid"):
        S.scenario("moon")


def test_required_keys_exist():
    keys = S.override_keys()
    for k in REQUIRED:
        assert k in keys


def test_overrides_parse_by_type():
    s = S.apply_overrides(S.scenario("indoor"), {
        "payload.mass": "3.5", "formation.offset": "0,0,1.2", "obstacle.enabled": "false",
        "seed": "4", "cable.quadrotor.length": "2", "push.times": "1, 2.5, 4"})
    assert s.payload.mass == 3.5 and isinstance(s.payload.mass, float)
    assert s.formation.offset == (0.0, 0.0, 1.2)
    assert s.obstacle.enabled is False
    assert s.seed == 4 and isinstance(s.seed, int)
    assert s.cable.quadrotor.length == 2.0
    assert s.push.times == (1.0, 2.5, 4.0)
    assert S.scenario("indoor").payload.mass == 1.5  # original untouched
    pp = S.plant_params(s)
    assert pp.world.payload.mass_kg == 3.5 and pp.world.cable.quadrotor_length_m == 2.0


def test_overrides_reject_unknown_and_bad_values():
    s = S.scenario("indoor")
    with pytest.raises(ValueError, match="payload.mass"):
        S.apply_overrides(s, {"payload.weight": "3"})
    with pytest.raises(ValueError, match="formation.offset"):
        S.apply_overrides(s, {"formation.offset": "1,2"})
    with pytest.raises(ValueError, match="obstacle.enabled"):
        S.apply_overrides(s, {"obstacle.enabled": "maybe"})
    with pytest.raises(ValueError, match=r"payload.mass = 40 is out of range: it must lie in \[0.05, 20\]"):
        S.apply_overrides(s, {"payload.mass": "40"})
    with pytest.raises(ValueError, match="cable.model = taut is not one of rigid, elastic"):
        S.apply_overrides(s, {"cable.model": "taut"})
    with pytest.raises(ValueError):
        S.apply_overrides(s, {"payload.mass": "heavy"})


def test_push_scenario_becomes_plant_pushes():
    pp = S.plant_params(S.scenario("push"))
    assert len(pp.disturbances.pushes) == len(S.scenario("push").push.times)
    assert pp.disturbances.pushes[0].force_world_n == (0.0, 40.0, 0.0)
