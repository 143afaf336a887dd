"""Mission scenarios: frozen, nested, overridable (``--set payload.mass=3.5``), loggable.

A :class:`Scenario` holds everything a run varies: the world (terrain, obstacle, friction
patches), the payload, the cables, the payload goal, the formation offset p^d of (10a), the
disturbances (pushes, wind, added mass), the seed. The observers are the robots' (``--set
observer.epsilon`` reaches both through the launcher's alias table).
:func:`plant_params` turns one into the sim plant's :class:`~cabletow.sim.plant.PlantParams`.

Formation offset sign (paper (10a), term ||p - p^q - p^d||): ``formation.offset`` is
p^d = p - p^q, the quadruped's CoM minus the quadrotor's position, world [m]. The default
(1.5, 0, -1.45) puts the quadrotor 1.45 m above the quadruped's CoM and 1.5 m behind it, i.e.
about over the trailing payload, high enough that its 1.5 m cable is taut and carries part of
the load while the quadruped pulls it along. (With the quadrotor much further forward its
cable drags the payload under it and the quadruped's own cable goes slack.)

Start layout (default cables): A1 trunk at the origin, payload centre at x ≈ -1.15 m (behind,
quadruped cable at 90 % of its length), quadrotor landed 0.6 m to the right (-y) of the payload.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from cabletow import params
from cabletow.params import UNITLESS, param, parameters
from cabletow.sim import plant as P
from cabletow.sim import px4_emulator_estimator as E
from cabletow.sim import world as W
from cabletow.sim.px4_emulator_params import Px4EmulatorParams

TRANSPORT_DISTANCE_M = 4.0
"""How far every scenario tows the payload along +x [m]."""


_WORLD = W.WorldParams()
"""The MuJoCo world's defaults: the scenario's world, payload and cable keys start from them."""


@parameters
class WorldSpec:
    terrain: str = param(_WORLD.terrain, UNITLESS, choices=("flat", "blocks"))
    """The floor: "flat", or "blocks" (parameters under ``terrain``)."""
    friction_patches: tuple[W.FrictionPatch, ...] = param((), UNITLESS)
    """Floor regions with their own friction (set by the scenario; not a command-line key)."""
    floor_friction: float = param(_WORLD.floor_friction, UNITLESS, (0.01, 3.0))
    """Floor sliding friction."""


@parameters
class PayloadSpec:
    mass: float = param(_WORLD.payload.mass_kg, "kg", (0.05, 20.0))
    """Payload mass (unknown to both robots)."""
    friction: float = param(_WORLD.payload.friction, UNITLESS, (0.0, 3.0))
    """Payload-floor sliding friction."""
    added_mass: float = param(0.0, "kg", (0.0, 20.0))
    """Mass added on top of the payload mid-run (0: none)."""
    added_at: float = param(math.inf, "s", (0.0, math.inf))
    """Time the mass is added."""


@parameters
class CableLength:
    length: float = param(_WORLD.cable.quadruped_length_m, "m", (0.3, 10.0))
    """Cable length L (taut at L)."""
    stiffness: float = param(_WORLD.cable.quadruped_stiffness_n_m, "N/m", (50.0, 1e6))
    """With ``cable.model=elastic``: stiffness beyond L. Default: a 1 mm nylon monofilament
    (E ≈ 3 GPa, A = 0.79 mm², EA ≈ 2.4 kN) 1 m long, EA / L; it stretches 6 mm under 15 N."""
    damping: float = param(_WORLD.cable.quadruped_damping_n_s_m, "N s/m", (0.0, 1e4))
    """With ``cable.model=elastic``: damping while taut (about 0.1 of critical for the 1.5 kg
    payload on the default quadruped cable)."""


@parameters
class CableSpec:
    quadruped: CableLength = CableLength()
    """The quadruped's cable (``--set cable.quadruped.length`` also sets the tether length its
    mission plans with, through the launcher's alias table)."""
    quadrotor: CableLength = CableLength(_WORLD.cable.quadrotor_length_m,
                                         stiffness=_WORLD.cable.quadrotor_stiffness_n_m,
                                         damping=_WORLD.cable.quadrotor_damping_n_s_m)
    """The quadrotor's: the same line, 1.5 m long (EA / L = 1.6 kN/m)."""
    model: str = param(_WORLD.cable.model, UNITLESS, choices=W.CABLE_MODELS)
    """"rigid" (each cable a stiff length limit) or "elastic" (a tension-only spring-damper with
    a dead band up to its length)."""


@parameters
class Goal:
    x: float = param(0.0, "m", (-100.0, 100.0))
    """Payload goal x, world (the scenario sets it 4 m ahead of the payload's start)."""
    y: float = param(0.0, "m", (-100.0, 100.0))
    """Payload goal y, world."""


@parameters
class Formation:
    offset: tuple[float, float, float] = param((1.5, 0.0, -1.45), "m", (-10.0, 10.0))
    """p^d = p - p^q of (10a): the quadruped's CoM minus the quadrotor's position, world."""


@parameters
class ObstacleSpec:
    enabled: bool = param(False, UNITLESS)
    """Whether the wall exists."""
    x: float = param(1.5, "m", (-100.0, 100.0))
    """Wall footprint centre x, world."""
    y: float = param(0.35, "m", (-100.0, 100.0))
    """Wall footprint centre y, world."""
    size: tuple[float, float, float] = param((0.2, 1.0, 2.0), "m", (0.01, 20.0))
    """Wall full extents x, y, z."""


@parameters
class PushSpec:
    force: float = param(0.0, "N", (0.0, 500.0))
    """Push magnitude on the quadruped trunk (0: no pushes)."""
    direction: tuple[float, float, float] = param((0.0, 1.0, 0.0), UNITLESS, (-100.0, 100.0))
    """Push direction, world (normalised)."""
    duration_s: float = param(0.3, "s", (0.0, 10.0))
    """Length of each push."""
    times: tuple[float, ...] = param((), "s", (0.0, 3600.0), variable_length=True)
    """Onsets of the pushes."""


@parameters
class WindSpec:
    speed: float = param(0.0, "m/s", (0.0, 15.0))
    """Mean wind speed."""
    direction_deg: float = param(90.0, "deg", (-360.0, 360.0))
    """Direction the wind blows towards, from +x."""
    gust_std: float = param(0.0, "m/s", (0.0, 5.0))
    """Gust velocity standard deviation per horizontal axis."""
    gust_time_constant_s: float = param(2.0, "s", (0.01, 60.0))
    """Gust correlation time."""


@parameters
class TerrainSpec:
    block_height: float = param(_WORLD.blocks.block_height_m, "m", (0.0, 0.15))
    """Maximum block height of the "blocks" terrain."""
    block_size: float = param(_WORLD.blocks.block_size_m, "m", (0.05, 2.0))
    """Block edge."""
    fill_fraction: float = param(_WORLD.blocks.fill_fraction, UNITLESS, (0.0, 1.0))
    """Fraction of grid cells holding a block."""
    seed: int = param(_WORLD.blocks.seed, UNITLESS, (0, 2**31 - 1))
    """Seed of the block layout."""


@parameters
class Px4Spec:
    estimator: str = param("vision", UNITLESS, choices=E.ESTIMATORS)
    """What the emulated PX4's telemetry carries: EKF2's estimate fusing external odometry
    ("vision", EKF2_EV_*: the paper's quadrotor flies on Fast-LIO2 lidar odometry indoors and
    outdoors, without GNSS), fusing a GNSS receiver ("gps", to study an outdoor flight on GPS),
    or the plant's truth ("ideal"); errors ``px4.vision.*`` / ``px4.gps.*``."""
    vision: E.EstimatorErrorParams = E.VISION
    """The errors of ``estimator=vision``."""
    gps: E.EstimatorErrorParams = E.GPS
    """The errors of ``estimator=gps``."""
    thrust_error: float = param(0.08, UNITLESS, (-0.5, 0.5))
    """The motors deliver (1 - thrust_error) of the thrust px4_link's curve assumes (propellers,
    motor and ESC spread: the thrust coefficient is rarely known to better than ~10 %)."""
    battery_sag_per_min: float = param(0.02, "1/min", (0.0, 0.5))
    """Thrust lost per minute at a fixed throttle as the battery sags (a 4S LiPo falling from
    ~16.4 V to ~14.8 V over a 10 min flight loses ~20 % of thrust, thrust ~ V^2; PX4 leaves it
    uncompensated unless MPC_BAT_SCALE_EN is set)."""


INTERFACES = ("lcm", "unitree_udp")


@parameters
class QuadrupedSpec:
    interface: str = param("lcm", UNITLESS, choices=INTERFACES)
    """How the plant's A1 meets the stack: "lcm" (LOW_STATE / LOW_CMD on the bus, the fast path)
    or "unitree_udp" (the A1's own LowState / LowCmd datagrams, through unitree_link)."""


@parameters
class Scenario:
    name: str = param("indoor", UNITLESS)
    """The scenario's name (one of :data:`SCENARIO_NAMES`)."""
    duration_s: float = param(40.0, "s", (0.0, 3600.0))
    """Mission length."""
    seed: int = param(0, UNITLESS, (0, 2**31 - 1))
    """Seed of all sensor noise and gusts."""
    world: WorldSpec = WorldSpec()
    """The floor."""
    payload: PayloadSpec = PayloadSpec()
    """The payload."""
    cable: CableSpec = CableSpec()
    """The two cables."""
    goal: Goal = Goal()
    """Where the payload goes."""
    formation: Formation = Formation()
    """The formation of (10a)."""
    obstacle: ObstacleSpec = ObstacleSpec()
    """The wall."""
    push: PushSpec = PushSpec()
    """Pushes on the quadruped."""
    wind: WindSpec = WindSpec()
    """Wind on the quadrotor."""
    terrain: TerrainSpec = TerrainSpec()
    """The "blocks" terrain."""
    quadruped: QuadrupedSpec = QuadrupedSpec()
    """The A1's interface."""
    px4: Px4Spec = Px4Spec()
    """The emulated PX4: estimator errors and the motors' thrust."""


SCENARIO_NAMES: tuple[str, ...] = ("indoor", "outdoor", "obstacle", "push", "terrain", "payload")


def payload_start_xy(s: Scenario) -> tuple[float, float]:
    """Payload centre at the start for scenario ``s``, world [m]."""
    p = W.payload_start_position(world_params(s))
    return float(p[0]), float(p[1])


def scenario(name: str = "indoor") -> Scenario:
    """The named scenario (see :data:`SCENARIO_NAMES`); goal = payload start + 4 m along +x."""
    base = Scenario(name=name)
    x0, y0 = payload_start_xy(base)
    base = dataclasses.replace(base, goal=Goal(x=x0 + TRANSPORT_DISTANCE_M, y=y0))
    if name == "indoor":
        return base
    if name == "outdoor":
        patches = (
            W.FrictionPatch(center_xy_m=(0.8, 0.0), size_xy_m=(0.8, 2.0), friction=0.35),
            W.FrictionPatch(center_xy_m=(1.8, 0.4), size_xy_m=(0.6, 1.2), friction=1.3),
            W.FrictionPatch(center_xy_m=(2.6, -0.3), size_xy_m=(0.8, 1.6), friction=0.5),
        )
        return dataclasses.replace(
            base, world=WorldSpec(friction_patches=patches),
            payload=PayloadSpec(friction=0.6),
            wind=WindSpec(speed=2.0, direction_deg=90.0, gust_std=1.0, gust_time_constant_s=2.0))
    if name == "obstacle":
        return dataclasses.replace(base, duration_s=50.0,
                                   obstacle=ObstacleSpec(enabled=True, x=1.5, y=0.35))
    if name == "push":
        return dataclasses.replace(base, push=PushSpec(force=40.0, direction=(0.0, 1.0, 0.0),
                                                       duration_s=0.3,
                                                       times=(5.0, 10.0, 15.0, 20.0, 25.0)))
    if name == "terrain":
        return dataclasses.replace(base, world=WorldSpec(terrain="blocks"),
                                   terrain=TerrainSpec(block_height=0.04))
    if name == "payload":
        return dataclasses.replace(base, payload=PayloadSpec(added_mass=2.0, added_at=15.0))
    raise ValueError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIO_NAMES)}")


# ------------------------------------------------------------------------------- overrides
def _settable(f: dataclasses.Field, value: Any) -> bool:
    """A leaf a command line can set: a number, flag, name or tuple of numbers."""
    if isinstance(value, tuple):
        return all(isinstance(e, (int, float)) for e in value) and (len(value) > 0 or f.metadata.get("variable_length"))
    return isinstance(value, (bool, int, float, str))


def override_keys(s: Scenario | None = None) -> list[str]:
    """All keys :func:`apply_overrides` accepts, sorted."""
    return sorted(path for path, f, value in params.leaves(s or Scenario()) if _settable(f, value))


def apply_overrides(s: Scenario, overrides: dict[str, str]) -> Scenario:
    """A copy of ``s`` with dotted keys set from text, each read by its parameter's kind
    (:func:`cabletow.params.parse_value`); ValueError naming the key for an unknown key, a bad
    value or one its declaration refuses."""
    keys = override_keys(s)
    for key in overrides:
        if key not in keys:
            raise ValueError(f"unknown scenario key {key!r}; valid keys: " + ", ".join(keys))
    try:
        return params.apply_sets(s, overrides)
    except params.ParamError as exc:
        raise ValueError(str(exc)) from None


def to_dict(s: Scenario) -> dict[str, Any]:
    """Plain nested dict of ``s`` (tuples as lists; infinities as the string "inf") for logs."""
    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(e) for e in v]
        if isinstance(v, float) and math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    return conv(s)


# ------------------------------------------------------------------------------- to plant
def world_params(s: Scenario) -> W.WorldParams:
    """The MuJoCo world of scenario ``s``."""
    walls = ()
    if s.obstacle.enabled:
        walls = (W.Wall(center_xy_m=(s.obstacle.x, s.obstacle.y), size_m=s.obstacle.size),)
    return W.WorldParams(
        floor_friction=s.world.floor_friction,
        terrain=s.world.terrain,
        blocks=W.BlocksTerrain(block_height_m=s.terrain.block_height,
                               block_size_m=s.terrain.block_size,
                               fill_fraction=s.terrain.fill_fraction, seed=s.terrain.seed),
        walls=walls,
        friction_patches=s.world.friction_patches,
        payload=W.PayloadParams(mass_kg=s.payload.mass, friction=s.payload.friction),
        cable=W.CableParams(quadruped_length_m=s.cable.quadruped.length,
                            quadrotor_length_m=s.cable.quadrotor.length, model=s.cable.model,
                            quadruped_stiffness_n_m=s.cable.quadruped.stiffness,
                            quadruped_damping_n_s_m=s.cable.quadruped.damping,
                            quadrotor_stiffness_n_m=s.cable.quadrotor.stiffness,
                            quadrotor_damping_n_s_m=s.cable.quadrotor.damping),
    )


def plant_params(s: Scenario) -> P.PlantParams:
    """Sim-plant parameters of scenario ``s`` (world + disturbances; sensor noise defaults)."""
    pushes: tuple[P.Push, ...] = ()
    if s.push.force != 0.0 and s.push.times:
        d = s.push.direction
        n = math.sqrt(sum(c * c for c in d)) or 1.0
        f = tuple(s.push.force * c / n for c in d)
        pushes = tuple(P.Push(force_world_n=f, start_s=t, duration_s=s.push.duration_s)
                       for t in s.push.times)
    wind = P.WindParams(mean_speed_m_s=s.wind.speed,
                        direction_rad=math.radians(s.wind.direction_deg),
                        gust_std_m_s=s.wind.gust_std,
                        gust_time_constant_s=s.wind.gust_time_constant_s)
    return P.PlantParams(
        world=world_params(s),
        disturbances=P.DisturbanceParams(pushes=pushes, wind=wind,
                                         added_mass_kg=s.payload.added_mass,
                                         added_at_s=s.payload.added_at),
    )


def px4_emulator_params(s: Scenario) -> Px4EmulatorParams:
    """The sim plant's PX4 emulator of scenario ``s``: its estimator errors, thrust error and
    battery sag; the estimator's noise seeded from ``s.seed``."""
    errors = {"vision": s.px4.vision, "gps": s.px4.gps, "ideal": None}[s.px4.estimator]
    return Px4EmulatorParams(estimator=errors, thrust_error=s.px4.thrust_error,
                             battery_sag_per_min=s.px4.battery_sag_per_min,
                             seed=int(np.random.SeedSequence([s.seed, PX4_SEED_STREAM]).generate_state(1)[0]))


PX4_SEED_STREAM = 19
"""Mixed with the scenario's seed for the PX4 emulator's noise (the plant's own draws keep theirs)."""


def obstacles(s: Scenario) -> list[tuple[tuple[float, float], tuple[float, float, float]]]:
    """True obstacles of ``s`` as (centre x-y [m], full size x, y, z [m]) (for metrics)."""
    if not s.obstacle.enabled:
        return []
    return [((s.obstacle.x, s.obstacle.y), tuple(s.obstacle.size))]
