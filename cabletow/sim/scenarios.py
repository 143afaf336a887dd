"""Mission scenarios: frozen, nested, overridable (``--set payload.mass=3.5``), loggable.

A :class:`Scenario` holds everything a run varies: the world (terrain, obstacle, friction
patches), the payload, the cables, the payload goal, the formation offset p^d of (10a), the
disturbances (pushes, wind, added mass), the observers' switch and epsilon, the seed.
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
from dataclasses import dataclass, field
from typing import Any

from cabletow.sim import plant as P
from cabletow.sim import world as W

TRANSPORT_DISTANCE_M = 4.0
"""How far every scenario tows the payload along +x [m]."""


@dataclass(frozen=True)
class WorldSpec:
    terrain: str = "flat"
    """"flat" or "blocks" (parameters under ``terrain``)."""
    friction_patches: tuple[W.FrictionPatch, ...] = ()
    """Floor regions with their own friction (not overridable from the command line)."""
    floor_friction: float = field(default=1.0, metadata={"bounds": (0.01, 3.0)})
    """Floor sliding friction [-]."""


@dataclass(frozen=True)
class PayloadSpec:
    mass: float = field(default=1.5, metadata={"bounds": (0.05, 20.0)})
    """Payload mass [kg]."""
    friction: float = field(default=0.5, metadata={"bounds": (0.0, 3.0)})
    """Payload-floor sliding friction [-]."""
    added_mass: float = field(default=0.0, metadata={"bounds": (0.0, 20.0)})
    """Mass added on top of the payload mid-run [kg] (0 = none)."""
    added_at: float = field(default=math.inf, metadata={"bounds": (0.0, math.inf)})
    """Time the mass is added [s]."""


@dataclass(frozen=True)
class CableLength:
    length: float = field(metadata={"bounds": (0.3, 10.0)})
    """Cable length L (taut at L) [m]."""
    stiffness: float = field(default=2400.0, metadata={"bounds": (50.0, 1e6)})
    """With ``cable.model=elastic``: stiffness beyond L [N/m]. Default: a 1 mm nylon
    monofilament (E ≈ 3 GPa, A = 0.79 mm², EA ≈ 2.4 kN) 1 m long, EA / L; it stretches 6 mm
    under 15 N."""
    damping: float = field(default=10.0, metadata={"bounds": (0.0, 1e4)})
    """With ``cable.model=elastic``: damping while taut [N·s/m] (about 0.1 of critical for the
    1.5 kg payload on the default quadruped cable)."""


@dataclass(frozen=True)
class CableSpec:
    quadruped: CableLength = field(default_factory=lambda: CableLength(1.0))
    quadrotor: CableLength = field(default_factory=lambda: CableLength(1.5, stiffness=1600.0))
    """The quadrotor's: the same line 1.5 m long (EA / L = 1.6 kN/m)."""
    model: str = "rigid"
    """"rigid" (each cable a stiff length limit) or "elastic" (a tension-only spring-damper with
    a dead band up to its length)."""

    def __post_init__(self) -> None:
        if self.model not in W.CABLE_MODELS:
            raise ValueError(f"cable.model must be one of {', '.join(W.CABLE_MODELS)}, got {self.model!r}")


@dataclass(frozen=True)
class Goal:
    x: float = 0.0
    """Payload goal x, world [m]."""
    y: float = 0.0
    """Payload goal y, world [m]."""


@dataclass(frozen=True)
class Formation:
    offset: tuple[float, float, float] = (1.5, 0.0, -1.45)
    """p^d = p - p^q (quadruped CoM minus quadrotor position), world [m] ((10a))."""


@dataclass(frozen=True)
class ObstacleSpec:
    enabled: bool = False
    """Whether the wall exists."""
    x: float = 1.5
    """Wall footprint centre x, world [m]."""
    y: float = 0.35
    """Wall footprint centre y, world [m]."""
    size: tuple[float, float, float] = (0.2, 1.0, 2.0)
    """Wall full extents x, y, z [m]."""


@dataclass(frozen=True)
class PushSpec:
    force: float = field(default=0.0, metadata={"bounds": (0.0, 500.0)})
    """Push magnitude on the quadruped trunk [N] (0 = no pushes)."""
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    """Push direction, world [-] (normalised)."""
    duration_s: float = field(default=0.3, metadata={"bounds": (0.0, 10.0)})
    """Length of each push [s]."""
    times: tuple[float, ...] = field(default=(), metadata={"variable_length": True})
    """Onsets of the pushes [s]."""


@dataclass(frozen=True)
class WindSpec:
    speed: float = field(default=0.0, metadata={"bounds": (0.0, 15.0)})
    """Mean wind speed [m/s]."""
    direction_deg: float = 90.0
    """Direction the wind blows towards, from +x [deg]."""
    gust_std: float = field(default=0.0, metadata={"bounds": (0.0, 5.0)})
    """Gust velocity std per horizontal axis [m/s]."""
    gust_time_constant_s: float = field(default=2.0, metadata={"bounds": (0.01, 60.0)})
    """Gust correlation time [s]."""


@dataclass(frozen=True)
class TerrainSpec:
    block_height: float = field(default=0.04, metadata={"bounds": (0.0, 0.15)})
    """Maximum block height of the "blocks" terrain [m]."""
    block_size: float = field(default=0.3, metadata={"bounds": (0.05, 2.0)})
    """Block edge [m]."""
    fill_fraction: float = field(default=0.5, metadata={"bounds": (0.0, 1.0)})
    """Fraction of grid cells holding a block [-]."""
    seed: int = 0
    """Seed of the block layout."""


@dataclass(frozen=True)
class ObserverSpec:
    enabled: bool = True
    """Both robots' disturbance observers (6), (7); False = estimates held at zero."""
    epsilon: float = field(default=0.05, metadata={"bounds": (1e-3, 1.0)})
    """High-gain parameter epsilon of (6), (7) [s]."""


INTERFACES = ("lcm", "unitree_udp")


@dataclass(frozen=True)
class QuadrupedSpec:
    interface: str = "lcm"
    """How the plant's A1 meets the stack: "lcm" (LOW_STATE / LOW_CMD on the bus, the fast path)
    or "unitree_udp" (the A1's own LowState / LowCmd datagrams, through unitree_link)."""

    def __post_init__(self) -> None:
        if self.interface not in INTERFACES:
            raise ValueError(f"quadruped.interface must be one of {', '.join(INTERFACES)}, got {self.interface!r}")


@dataclass(frozen=True)
class Scenario:
    name: str = "indoor"
    duration_s: float = field(default=40.0, metadata={"bounds": (0.0, 3600.0)})
    """Mission length [s]."""
    seed: int = 0
    """Seed of all sensor noise and gusts."""
    world: WorldSpec = field(default_factory=WorldSpec)
    payload: PayloadSpec = field(default_factory=PayloadSpec)
    cable: CableSpec = field(default_factory=CableSpec)
    goal: Goal = field(default_factory=Goal)
    formation: Formation = field(default_factory=Formation)
    obstacle: ObstacleSpec = field(default_factory=ObstacleSpec)
    push: PushSpec = field(default_factory=PushSpec)
    wind: WindSpec = field(default_factory=WindSpec)
    terrain: TerrainSpec = field(default_factory=TerrainSpec)
    observer: ObserverSpec = field(default_factory=ObserverSpec)
    quadruped: QuadrupedSpec = field(default_factory=QuadrupedSpec)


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
def _leaves(obj: Any, prefix: str = "") -> dict[str, tuple[Any, dataclasses.Field]]:
    """Overridable leaves: dotted key -> (current value, field)."""
    out: dict[str, tuple[Any, dataclasses.Field]] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            out.update(_leaves(v, key + "."))
        elif isinstance(v, (bool, int, float, str)) or (
                isinstance(v, tuple) and all(isinstance(e, (int, float)) for e in v)
                and (len(v) > 0 or f.metadata.get("variable_length"))):
            out[key] = (v, f)
    return out


def override_keys(s: Scenario | None = None) -> list[str]:
    """All keys :func:`apply_overrides` accepts, sorted."""
    return sorted(_leaves(s or Scenario()))


def _parse(key: str, text: str, current: Any, f: dataclasses.Field) -> Any:
    text = str(text).strip()
    try:
        if isinstance(current, bool):
            t = text.lower()
            if t in ("true", "1", "yes", "on"):
                return True
            if t in ("false", "0", "no", "off"):
                return False
            raise ValueError("expected true/false")
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float):
            return float(text)
        if isinstance(current, str):
            return text
        parts = [p for p in text.replace("(", "").replace(")", "").split(",") if p.strip()]
        vals = tuple(float(p) for p in parts)
        if not f.metadata.get("variable_length") and len(vals) != len(current):
            raise ValueError(f"expected {len(current)} comma-separated numbers")
        return vals
    except ValueError as e:
        raise ValueError(f"bad value {text!r} for {key} (current {current!r}): {e}") from None


def _replace_path(obj: Any, path: list[str], value: Any) -> Any:
    if len(path) == 1:
        return dataclasses.replace(obj, **{path[0]: value})
    child = getattr(obj, path[0])
    return dataclasses.replace(obj, **{path[0]: _replace_path(child, path[1:], value)})


def apply_overrides(s: Scenario, overrides: dict[str, str]) -> Scenario:
    """A copy of ``s`` with dotted keys set from strings, each parsed by its field's type
    (float, int, bool "true/false", str, tuple of floats "x,y,z"). Unknown key or bad value ->
    ValueError naming the valid keys; a number outside its field's ``bounds`` -> ValueError with
    the range."""
    for key, text in overrides.items():
        leaves = _leaves(s)
        if key not in leaves:
            raise ValueError(f"unknown scenario key {key!r}; valid keys: "
                             + ", ".join(sorted(leaves)))
        current, f = leaves[key]
        value = _parse(key, text, current, f)
        lo, hi = f.metadata.get("bounds", (-math.inf, math.inf))
        if isinstance(value, float) and not lo <= value <= hi:
            raise ValueError(f"{key} = {text} is out of range: it must lie in [{lo:g}, {hi:g}]")
        s = _replace_path(s, key.split("."), value)
    return s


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


def obstacles(s: Scenario) -> list[tuple[tuple[float, float], tuple[float, float, float]]]:
    """True obstacles of ``s`` as (centre x-y [m], full size x, y, z [m]) (for metrics)."""
    if not s.obstacle.enabled:
        return []
    return [((s.obstacle.x, s.obstacle.y), tuple(s.obstacle.size))]
