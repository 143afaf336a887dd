"""The MuJoCo world of the sim plant: A1 + quadrotor + cable-towed payload + terrain.

Built with ``mujoco.MjSpec`` from the same A1 URDF that pinocchio loads
(:func:`cabletow.models.a1.urdf_path`); mesh visuals are dropped (MuJoCo cannot read the
``.dae`` files), the URDF's primitive collision shapes and inertials are kept exactly.

Frames: world ENU (x = transport direction, z up), bodies FLU, quaternions (w, x, y, z).

Bodies and what connects them
-----------------------------
* ``base`` (freejoint ``root``) -> ``trunk`` -> four legs (URDF tree, static links not fused so
  every URDF link keeps its name; foot spheres of radius :data:`a1.FOOT_RADIUS_M`).
* ``quadrotor`` (freejoint), mass/inertia from :class:`QuadrotorModel`, four rotor sites in X
  configuration, one thrust actuator per rotor (site transmission, force along the rotor's
  +z and the reaction yaw torque, ctrl = rotor thrust [N]).
* ``payload`` (freejoint box with a rounded front runner so it can be dragged over low steps).
* Two cables: spatial tendons ``cable_quadruped`` (trunk rear -> payload front) and
  ``cable_quadrotor`` (under the quadrotor -> payload top), each ``limited`` with range
  [0, L]: slack (no force) below L, a pull-only limit constraint at L.

Collision bits: static world and payload contype 1 / conaffinity 1; A1 contype 2 /
conaffinity 1 (no self-collision); quadrotor contype 4 / conaffinity 3 (hits everything).
Geom groups (what a lidar can be told to see): 0 static world (floor, blocks, walls, patches),
1 quadruped, 2 quadrotor, 3 payload, 5 decoration (never collides, never seen).
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass, field

import mujoco
import numpy as np

from cabletow.models import a1
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.quadruped.mission import TowMissionParams

# ------------------------------------------------------------------------------- names
ROOT_BODY = "base"
TRUNK_BODY = a1.TRUNK_LINK
QUADROTOR_BODY = "quadrotor"
PAYLOAD_BODY = "payload"
CABLE_QUADRUPED = "cable_quadruped"
CABLE_QUADROTOR = "cable_quadrotor"
SITE_QUADRUPED_TOW = "quadruped_tow"
SITE_QUADROTOR_TOW = "quadrotor_tow"
CABLE_MODELS = ("rigid", "elastic")
SITE_PAYLOAD_QUADRUPED = "payload_quadruped_attach"
SITE_PAYLOAD_QUADROTOR = "payload_quadrotor_attach"
SITE_IMU = "imu"
SITE_LIDAR = {"quadruped": "quadruped_lidar", "quadrotor": "quadrotor_lidar"}
ROTOR_SITES: tuple[str, ...] = ("rotor_fr", "rotor_rl", "rotor_fl", "rotor_rr")
"""Rotor order used by :func:`mix` (PX4 quad-X numbering 1..4: FR, RL, FL, RR)."""
ROTOR_YAW_SIGN: tuple[float, ...] = (-1.0, -1.0, 1.0, 1.0)
"""Sign of each rotor's reaction torque about body +z (up): PX4 rotors 1, 2 spin CCW seen
from above (reaction torque clockwise, -z), rotors 3, 4 spin CW (+z)."""
ACCEL_SENSOR = "imu_accel"

LANDED_DISTANCE_M = 0.005
"""Quadrotor counts as landed when its box is within this distance of a surface [m]."""

GROUP_STATIC, GROUP_QUADRUPED, GROUP_QUADROTOR, GROUP_PAYLOAD, GROUP_DECOR = 0, 1, 2, 3, 5


# ------------------------------------------------------------------------------- params
@dataclass(frozen=True)
class Wall:
    """A box obstacle standing on the floor."""

    center_xy_m: tuple[float, float] = (2.0, 0.3)
    """Centre of the footprint, world [m]."""
    size_m: tuple[float, float, float] = (0.2, 1.0, 2.0)
    """Full extents along x, y, z [m] (z = height)."""


@dataclass(frozen=True)
class FrictionPatch:
    """A floor region with its own sliding friction (a 1 mm thin box on the floor); on a patch
    the patch's coefficient applies to feet and payload alike."""

    center_xy_m: tuple[float, float]
    """Centre, world [m]."""
    size_xy_m: tuple[float, float]
    """Full extents along x, y [m]."""
    friction: float
    """Sliding friction coefficient [-]."""


@dataclass(frozen=True)
class BlocksTerrain:
    """Unstructured terrain: a random grid of flat-topped boxes on the floor."""

    block_height_m: float = 0.04
    """Maximum block height [m]; each block's height is uniform in [0.5, 1] of this."""
    block_size_m: float = 0.30
    """Edge of the square blocks [m]."""
    region_x_m: tuple[float, float] = (0.4, 4.6)
    """x range the blocks cover, world [m]."""
    region_y_m: tuple[float, float] = (-1.2, 1.2)
    """y range the blocks cover, world [m]."""
    fill_fraction: float = 0.5
    """Probability that a grid cell holds a block [-]."""
    seed: int = 0
    """Seed of the block layout (layout is part of the world, not of the noise)."""


@dataclass(frozen=True)
class PayloadParams:
    mass_kg: float = 1.5
    """Payload mass [kg]."""
    size_m: tuple[float, float, float] = (0.30, 0.30, 0.20)
    """Full extents of the payload box [m]."""
    friction: float = 0.5
    """Sliding friction payload-floor [-] (the payload's contacts use it, priority 1)."""
    runner_radius_m: float = 0.05
    """Radius of the rounded front runner (a capsule along the front-bottom edge) [m]."""
    added_mass_size_m: tuple[float, float, float] = (0.15, 0.15, 0.10)
    """Full extents of the box added on top (for its inertia and CoM shift) [m]."""


@dataclass(frozen=True)
class CableParams:
    quadruped_length_m: float = TowMissionParams().tether_length_m
    """Length L of the quadruped's cable (taut at L) [m]; by default the tether the quadruped's
    mission declares it carries."""
    quadrotor_length_m: float = 1.5
    """Length L^q of the quadrotor's cable [m]."""
    model: str = "elastic"
    """"elastic": a tension-only spring with a dead band up to L, damped only while taut (a
    monofilament line); "rigid": each cable a tendon length limit (a stiff constraint,
    ``solref_*``)."""
    quadruped_stiffness_n_m: float = 2400.0
    """Elastic: the quadruped cable's stiffness beyond L [N/m] (EA / L)."""
    quadruped_damping_n_s_m: float = 10.0
    """Elastic: the quadruped cable's damping while taut [N·s/m]."""
    quadrotor_stiffness_n_m: float = 1600.0
    """Elastic: the quadrotor cable's stiffness beyond L^q [N/m]."""
    quadrotor_damping_n_s_m: float = 10.0
    """Elastic: the quadrotor cable's damping while taut [N·s/m]."""
    solref_timeconst_s: float = 0.01
    """Limit-constraint time constant (cable elasticity; >= 2 timesteps) [s]."""
    solref_dampratio: float = 1.0
    """Limit-constraint damping ratio [-]."""
    initial_distance_fraction: float = 0.9
    """Initial straight-line distance of the quadruped's cable ends as a fraction of L [-]."""


@dataclass(frozen=True)
class WorldParams:
    """Everything that shapes the MuJoCo model (not the noise, not the disturbances)."""

    timestep_s: float = 0.001
    """Physics timestep [s]."""
    floor_friction: float = 1.0
    """Floor sliding friction [-]."""
    foot_friction: float = 0.8
    """A1 foot sliding friction [-] (combined with the floor's by max)."""
    joint_armature_kg_m2: float = 0.0
    """Reflected rotor inertia added on the 12 joints [kg·m^2] (0 = as the URDF/pinocchio)."""
    joint_damping_nm_s_rad: float = 0.0
    """Viscous joint damping [N·m·s/rad]."""
    terrain: str = "flat"
    """"flat" or "blocks"."""
    blocks: BlocksTerrain = field(default_factory=BlocksTerrain)
    walls: tuple[Wall, ...] = ()
    friction_patches: tuple[FrictionPatch, ...] = ()
    payload: PayloadParams = field(default_factory=PayloadParams)
    cable: CableParams = field(default_factory=CableParams)
    quadrotor: QuadrotorModel = field(default_factory=QuadrotorModel)
    quadrotor_start_offset_m: tuple[float, float] = (0.0, -0.6)
    """Landed quadrotor's x-y position relative to the payload's start [m]."""
    trunk_tow_site_m: tuple[float, float, float] = a1.TOW_SITE_TRUNK_M
    """Cable attachment on the trunk (rear top edge), trunk frame [m]: the A1's."""
    quadruped_lidar_site_m: tuple[float, float, float] = (0.10, 0.0, 0.09)
    """Lidar on the trunk, trunk frame [m]."""
    quadrotor_lidar_site_m: tuple[float, float, float] = (0.0, 0.0, 0.05)
    """Lidar on the quadrotor, body frame [m]."""


# ------------------------------------------------------------------------------- helpers
def _a1_spec() -> mujoco.MjSpec:
    """The A1 URDF as an MjSpec, visuals stripped, static links kept as named bodies."""
    txt = a1.urdf_path().read_text()
    txt = re.sub(r"<visual>.*?</visual>", "", txt, flags=re.S)
    txt = re.sub(
        r"(<robot[^>]*>)",
        r'\1<mujoco><compiler discardvisual="true" fusestatic="false"/></mujoco>',
        txt,
        count=1,
    )
    return mujoco.MjSpec.from_string(txt)


def _box_inertia(mass_kg: float, size_m: tuple[float, float, float]) -> np.ndarray:
    x, y, z = size_m
    return mass_kg / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


def payload_inertial(
    params: PayloadParams, added_mass_kg: float = 0.0
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass [kg], CoM in the payload frame [m] (3,) and principal inertia about it [kg·m^2]
    (3,) of the payload, with ``added_mass_kg`` of box resting centred on its top (rigidly
    attached)."""
    m0 = params.mass_kg
    i0 = _box_inertia(m0, params.size_m)
    if added_mass_kg <= 0.0:
        return m0, np.zeros(3), i0
    ma = added_mass_kg
    za = 0.5 * params.size_m[2] + 0.5 * params.added_mass_size_m[2]
    m = m0 + ma
    zc = ma * za / m
    ia = _box_inertia(ma, params.added_mass_size_m)
    # parallel axis about the combined CoM (shift along z only)
    d0, da = zc, za - zc
    inertia = i0 + ia + np.array([m0 * d0**2 + ma * da**2] * 2 + [0.0])
    return m, np.array([0.0, 0.0, zc]), inertia


def payload_start_position(params: WorldParams) -> np.ndarray:
    """Payload centre at the start, world [m] (3,): straight behind the A1 so that the
    quadruped's cable spans ``initial_distance_fraction`` of its length."""
    L = params.cable.quadruped_length_m
    hx, _, hz = (0.5 * s for s in params.payload.size_m)
    tow = np.array(params.trunk_tow_site_m)
    tow_z = stand_trunk_height_m() + tow[2]
    dz = tow_z - hz  # payload attachment is on the front face at the centre height
    d = params.cable.initial_distance_fraction * L
    dx = math.sqrt(max(d * d - dz * dz, 0.0))
    return np.array([tow[0] - dx - hx, 0.0, hz])


@functools.cache
def stand_trunk_height_m() -> float:
    """Trunk height [m] with the stand posture and the foot spheres touching flat ground
    (≈ 0.299 m for the example-robot-data A1)."""
    spec = _a1_spec()
    spec.body(ROOT_BODY).add_freejoint(name="root")
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qpos[:3] = 0.0
    d.qpos[3:7] = (1, 0, 0, 0)
    for name, q in zip(a1.JOINT_NAMES, a1.STAND_JOINT_POSITIONS_RAD):
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = q
    mujoco.mj_kinematics(m, d)
    z = min(d.xpos[m.body(f).id][2] for f in a1.FOOT_FRAMES)
    return float(-(z - a1.FOOT_RADIUS_M))


# ------------------------------------------------------------------------------- builder
def build_spec(params: WorldParams) -> mujoco.MjSpec:
    """The whole world as an (uncompiled) MjSpec. The order of the steps fixes the ids of the
    compiled model's bodies, geoms and actuators."""
    spec = _a1_spec()
    _set_options(spec, params)
    _add_a1(spec, params)
    _add_static_world(spec.worldbody, params)
    p0 = payload_start_position(params)
    _add_payload(spec.worldbody, params.payload, p0)
    _add_quadrotor(spec, params, p0)
    _add_cables(spec, params.cable)
    return spec


def _set_options(spec: mujoco.MjSpec, params: WorldParams) -> None:
    """Model name, timestep, gravity, integrator and friction cone."""
    spec.modelname = "cabletow_world"
    spec.compiler.discardvisual = False  # URDF visuals are already stripped; keep decor geoms
    spec.option.timestep = params.timestep_s
    spec.option.gravity = [0.0, 0.0, -GRAVITY_M_S2]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC


def _add_a1(spec: mujoco.MjSpec, params: WorldParams) -> None:
    """The A1 (already in ``spec`` from its URDF): freejoint, collision bits, foot spheres,
    motors, IMU, tow and lidar sites."""
    base = spec.body(ROOT_BODY)
    base.add_freejoint(name="root")
    foot_bodies = set(a1.FOOT_FRAMES)
    for body in spec.bodies:
        if body.name in ("world",):
            continue
        for g in body.geoms:
            g.contype, g.conaffinity, g.group = 2, 1, GROUP_QUADRUPED
            if body.name in foot_bodies:
                g.name = f"{body.name}_geom"
                g.size = [a1.FOOT_RADIUS_M, 0, 0]
                g.friction = [params.foot_friction, 0.005, 0.0001]
                g.condim = 3
    for name in a1.JOINT_NAMES:
        j = spec.joint(name)
        j.armature = params.joint_armature_kg_m2
        j.damping = [params.joint_damping_nm_s_rad, 0.0, 0.0]
        spec.add_actuator(
            name=f"{name[:-6]}_motor",
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrllimited=True,
            ctrlrange=[-a1.MOTOR_TORQUE_LIMIT_NM, a1.MOTOR_TORQUE_LIMIT_NM],
        )
    trunk = spec.body(TRUNK_BODY)
    trunk.add_site(name=SITE_IMU, pos=[0, 0, 0], size=[0.01, 0, 0])
    trunk.add_site(name=SITE_QUADRUPED_TOW, pos=list(params.trunk_tow_site_m), size=[0.01, 0, 0])
    trunk.add_site(name=SITE_LIDAR["quadruped"], pos=list(params.quadruped_lidar_site_m),
                   size=[0.02, 0, 0])
    spec.add_sensor(name=ACCEL_SENSOR, type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=SITE_IMU)


def _add_static_world(wb: mujoco.MjsBody, params: WorldParams) -> None:
    """Floor, terrain, walls, friction patches (static world, group 0)."""
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                friction=[params.floor_friction, 0.005, 0.0001], group=GROUP_STATIC,
                rgba=[0.8, 0.8, 0.8, 1])
    if params.terrain == "blocks":
        for i, (cx, cy, h) in enumerate(terrain_blocks(params.blocks)):
            s = 0.5 * params.blocks.block_size_m
            wb.add_geom(name=f"block_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[cx, cy, 0.5 * h],
                        size=[s, s, 0.5 * h], friction=[params.floor_friction, 0.005, 0.0001],
                        group=GROUP_STATIC, rgba=[0.55, 0.5, 0.45, 1])
    elif params.terrain != "flat":
        raise ValueError(f"unknown terrain {params.terrain!r}; valid: 'flat', 'blocks'")
    for i, w in enumerate(params.walls):
        sx, sy, sz = w.size_m
        wb.add_geom(name=f"wall_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                    pos=[w.center_xy_m[0], w.center_xy_m[1], 0.5 * sz],
                    size=[0.5 * sx, 0.5 * sy, 0.5 * sz], group=GROUP_STATIC,
                    rgba=[0.6, 0.3, 0.3, 1])
    for i, p in enumerate(params.friction_patches):
        wb.add_geom(name=f"patch_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                    pos=[p.center_xy_m[0], p.center_xy_m[1], 0.0005],
                    size=[0.5 * p.size_xy_m[0], 0.5 * p.size_xy_m[1], 0.0005],
                    friction=[p.friction, 0.005, 0.0001], priority=2, group=GROUP_STATIC,
                    rgba=[0.3, 0.5, 0.8, 1] if p.friction < params.floor_friction
                    else [0.4, 0.7, 0.3, 1])


def _add_payload(wb: mujoco.MjsBody, pp: PayloadParams, p0: np.ndarray) -> None:
    """The payload at ``p0`` (world [m]): box, front runner, the (invisible until added) extra
    mass, the cables' attachment sites."""
    hx, hy, hz = (0.5 * s for s in pp.size_m)
    payload = wb.add_body(name=PAYLOAD_BODY, pos=list(p0))
    payload.add_freejoint(name="payload_root")
    mass, ipos, inertia = payload_inertial(pp)
    payload.explicitinertial = True
    payload.simple = 0  # its CoM moves when mass is added mid-run (mj_setConst must accept it)
    payload.mass, payload.ipos, payload.inertia = mass, list(ipos), list(inertia)
    pfric = [pp.friction, 0.005, 0.0001]
    payload.add_geom(name="payload_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                     friction=pfric, priority=1, group=GROUP_PAYLOAD, rgba=[0.9, 0.6, 0.1, 1])
    r = pp.runner_radius_m
    payload.add_geom(name="payload_runner", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                     fromto=[hx, -(hy - r), -hz + r, hx, hy - r, -hz + r], size=[r, 0, 0],
                     friction=pfric, priority=1, group=GROUP_PAYLOAD, rgba=[0.9, 0.6, 0.1, 1])
    ah = [0.5 * s for s in pp.added_mass_size_m]
    payload.add_geom(name="added_mass_visual", type=mujoco.mjtGeom.mjGEOM_BOX, size=ah,
                     pos=[0, 0, hz + ah[2]], contype=0, conaffinity=0, group=GROUP_DECOR,
                     rgba=[0.2, 0.2, 0.9, 0.0])
    payload.add_site(name=SITE_PAYLOAD_QUADRUPED, pos=[hx, 0, 0], size=[0.01, 0, 0])
    payload.add_site(name=SITE_PAYLOAD_QUADROTOR, pos=[0, 0, hz], size=[0.01, 0, 0])


def _add_quadrotor(spec: mujoco.MjSpec, params: WorldParams, p0: np.ndarray) -> None:
    """The quadrotor, landed beside the payload's start ``p0`` (world [m]): box, tow and lidar
    sites, four rotor sites each with its thrust actuator."""
    qm = params.quadrotor
    bx, by, bz = (0.5 * s for s in qm.body_size_m)
    qpos0 = [p0[0] + params.quadrotor_start_offset_m[0], p0[1] + params.quadrotor_start_offset_m[1],
             bz]
    quad = spec.worldbody.add_body(name=QUADROTOR_BODY, pos=qpos0)
    quad.add_freejoint(name="quadrotor_root")
    quad.explicitinertial = True
    quad.mass, quad.ipos, quad.inertia = qm.mass_kg, [0, 0, 0], list(qm.inertia_kg_m2)
    quad.add_geom(name="quadrotor_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[bx, by, bz],
                  contype=4, conaffinity=3, group=GROUP_QUADROTOR, rgba=[0.2, 0.2, 0.2, 1])
    quad.add_site(name=SITE_QUADROTOR_TOW, pos=[0, 0, -bz], size=[0.01, 0, 0])
    quad.add_site(name=SITE_LIDAR["quadrotor"], pos=list(params.quadrotor_lidar_site_m),
                  size=[0.02, 0, 0])
    for (px, py), name, s in zip(rotor_positions_xy(qm), ROTOR_SITES, ROTOR_YAW_SIGN):
        quad.add_site(name=name, pos=[px, py, bz], size=[0.02, 0, 0])
        spec.add_actuator(
            name=f"{name}_thrust", target=name, trntype=mujoco.mjtTrn.mjTRN_SITE,
            gear=[0, 0, 1, 0, 0, s * qm.rotor_yaw_moment_m],
            ctrllimited=True, ctrlrange=[0.0, qm.rotor_max_thrust_n],
        )


def _add_cables(spec: mujoco.MjSpec, cp: CableParams) -> None:
    """The two cables as spatial tendons between their end sites: rigid (a length limit) or
    elastic (a spring with a dead band)."""
    if cp.model not in CABLE_MODELS:
        raise ValueError(f"cable model must be one of {', '.join(CABLE_MODELS)}, got {cp.model!r}")
    for name, a, b, L, k in (
        (CABLE_QUADRUPED, SITE_QUADRUPED_TOW, SITE_PAYLOAD_QUADRUPED, cp.quadruped_length_m, cp.quadruped_stiffness_n_m),
        (CABLE_QUADROTOR, SITE_QUADROTOR_TOW, SITE_PAYLOAD_QUADROTOR, cp.quadrotor_length_m, cp.quadrotor_stiffness_n_m),
    ):
        if cp.model == "rigid":
            t = spec.add_tendon(name=name, limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                                range=[0.0, L], width=0.004, rgba=[0.1, 0.1, 0.1, 1])
            t.solref_limit = [cp.solref_timeconst_s, cp.solref_dampratio]
        else:  # a spring with a dead band [0, L]: no force while slack (MuJoCo's two springlengths)
            t = spec.add_tendon(name=name, limited=mujoco.mjtLimited.mjLIMITED_FALSE,
                                width=0.004, rgba=[0.1, 0.1, 0.1, 1])
            t.springlength = [0.0, L]
            t.stiffness = [k, 0.0, 0.0]  # linear term only
        t.wrap_site(a)
        t.wrap_site(b)


def rotor_positions_xy(qm: QuadrotorModel) -> np.ndarray:
    """(4, 2) rotor positions in the body x-y plane [m], order :data:`ROTOR_SITES`."""
    a = qm.arm_length_m / math.sqrt(2.0)
    return np.array([[a, -a], [-a, a], [a, a], [-a, -a]])


def allocation_matrix(qm: QuadrotorModel) -> np.ndarray:
    """(4, 4) map from rotor thrusts [N] to (collective thrust [N], body torque FLU [N·m])."""
    xy = rotor_positions_xy(qm)
    A = np.zeros((4, 4))
    A[0] = 1.0
    A[1] = xy[:, 1]  # tau_x = y * f
    A[2] = -xy[:, 0]  # tau_y = -x * f
    A[3] = np.array(ROTOR_YAW_SIGN) * qm.rotor_yaw_moment_m
    return A


def mix(thrust_n: float, torque_body_nm: np.ndarray, qm: QuadrotorModel | None = None
        ) -> np.ndarray:
    """Rotor thrusts [N] (4,), order :data:`ROTOR_SITES`, realising the collective thrust
    ``thrust_n`` [N] (body +z) and body torque ``torque_body_nm`` [N·m] (FLU), each clipped to
    [0, rotor_max_thrust_n]. Under saturation the yaw torque is given up first (scaled down
    until the roll/pitch/thrust solution fits), then plain clipping. Non-finite input -> zeros.
    """
    qm = qm or QuadrotorModel()
    tau = np.asarray(torque_body_nm, dtype=float).reshape(3)
    if not (np.isfinite(thrust_n) and np.all(np.isfinite(tau))):
        return np.zeros(4)
    A_inv = _alloc_inv(qm)
    fmax = qm.rotor_max_thrust_n
    w = np.array([thrust_n, tau[0], tau[1], tau[2]])
    f = A_inv @ w
    if np.any(f < 0.0) or np.any(f > fmax):
        f_no_yaw = A_inv @ np.array([thrust_n, tau[0], tau[1], 0.0])
        f_yaw = f - f_no_yaw
        # largest yaw scale in [0, 1] keeping all rotors in range
        s = 1.0
        for fi, di in zip(f_no_yaw, f_yaw):
            if di > 0 and fi + di > fmax:
                s = min(s, max(0.0, (fmax - fi) / di))
            elif di < 0 and fi + di < 0.0:
                s = min(s, max(0.0, -fi / di))
        f = f_no_yaw + s * f_yaw
    return np.clip(f, 0.0, fmax)


@functools.cache
def _alloc_inv(qm: QuadrotorModel) -> np.ndarray:
    return np.linalg.inv(allocation_matrix(qm))


def terrain_blocks(b: BlocksTerrain) -> list[tuple[float, float, float]]:
    """Block centres x, y and heights [m] of the unstructured terrain (deterministic in seed)."""
    rng = np.random.default_rng(b.seed)
    xs = np.arange(b.region_x_m[0] + 0.5 * b.block_size_m, b.region_x_m[1], b.block_size_m)
    ys = np.arange(b.region_y_m[0] + 0.5 * b.block_size_m, b.region_y_m[1], b.block_size_m)
    out = []
    for x in xs:
        for y in ys:
            if rng.random() < b.fill_fraction:
                out.append((float(x), float(y), float(b.block_height_m * rng.uniform(0.5, 1.0))))
    return out


@dataclass(frozen=True)
class WorldIndex:
    """Ids into a compiled model, resolved once by name."""

    root_body: int
    trunk_body: int
    quadrotor_body: int
    payload_body: int
    qpos_root: int
    dof_root: int
    qpos_quadrotor: int
    dof_quadrotor: int
    qpos_payload: int
    dof_payload: int
    joint_qpos: np.ndarray
    """(12,) qpos addresses of the A1 joints, Unitree order."""
    joint_dof: np.ndarray
    """(12,) dof addresses of the A1 joints, Unitree order."""
    motor_actuators: np.ndarray
    """(12,) actuator ids of the A1 motors, Unitree order."""
    rotor_actuators: np.ndarray
    """(4,) actuator ids of the rotors, order :data:`ROTOR_SITES`."""
    foot_geoms: np.ndarray
    """(4,) geom ids of the foot spheres, Unitree order."""
    cable_tendons: dict[str, int]
    cable_sites: dict[str, tuple[int, int]]
    """tendon name -> (robot-side site id, payload-side site id)."""
    lidar_sites: dict[str, int]
    robot_bodies: dict[str, np.ndarray]
    """"quadruped"/"quadrotor" -> body ids of that robot."""
    quadrotor_geom: int
    trunk_geoms: np.ndarray
    """geom ids of the trunk body (a fall = one of them touching something)."""
    added_mass_geom: int
    accel_sensor_adr: int


def index(m: mujoco.MjModel) -> WorldIndex:
    """Resolve the ids of the named parts of a model built by :func:`build_spec`."""
    def jnt(name: str) -> int:
        return m.joint(name).id

    root_b = m.body(ROOT_BODY).id
    a1_bodies = np.array([i for i in range(m.nbody) if i != 0 and m.body_rootid[i] == root_b])
    return WorldIndex(
        root_body=root_b,
        trunk_body=m.body(TRUNK_BODY).id,
        quadrotor_body=m.body(QUADROTOR_BODY).id,
        payload_body=m.body(PAYLOAD_BODY).id,
        qpos_root=int(m.jnt_qposadr[jnt("root")]),
        dof_root=int(m.jnt_dofadr[jnt("root")]),
        qpos_quadrotor=int(m.jnt_qposadr[jnt("quadrotor_root")]),
        dof_quadrotor=int(m.jnt_dofadr[jnt("quadrotor_root")]),
        qpos_payload=int(m.jnt_qposadr[jnt("payload_root")]),
        dof_payload=int(m.jnt_dofadr[jnt("payload_root")]),
        joint_qpos=np.array([m.jnt_qposadr[jnt(n)] for n in a1.JOINT_NAMES]),
        joint_dof=np.array([m.jnt_dofadr[jnt(n)] for n in a1.JOINT_NAMES]),
        motor_actuators=np.array([m.actuator(f"{n[:-6]}_motor").id for n in a1.JOINT_NAMES]),
        rotor_actuators=np.array([m.actuator(f"{n}_thrust").id for n in ROTOR_SITES]),
        foot_geoms=np.array([m.geom(f"{f}_geom").id for f in a1.FOOT_FRAMES]),
        cable_tendons={n: m.tendon(n).id for n in (CABLE_QUADRUPED, CABLE_QUADROTOR)},
        cable_sites={
            CABLE_QUADRUPED: (m.site(SITE_QUADRUPED_TOW).id, m.site(SITE_PAYLOAD_QUADRUPED).id),
            CABLE_QUADROTOR: (m.site(SITE_QUADROTOR_TOW).id, m.site(SITE_PAYLOAD_QUADROTOR).id),
        },
        lidar_sites={k: m.site(v).id for k, v in SITE_LIDAR.items()},
        robot_bodies={"quadruped": a1_bodies,
                      "quadrotor": np.array([m.body(QUADROTOR_BODY).id])},
        quadrotor_geom=m.geom("quadrotor_box").id,
        trunk_geoms=np.flatnonzero(m.geom_bodyid == m.body(TRUNK_BODY).id),
        added_mass_geom=m.geom("added_mass_visual").id,
        accel_sensor_adr=int(m.sensor_adr[m.sensor(ACCEL_SENSOR).id]),
    )


def build_model(params: WorldParams) -> tuple[mujoco.MjModel, WorldIndex]:
    """Compile the world; returns the model and its id index."""
    m = build_spec(params).compile()
    return m, index(m)


def initial_qpos(m: mujoco.MjModel, idx: WorldIndex) -> np.ndarray:
    """qpos of the start: A1 standing at the origin (stand posture, feet on the ground),
    payload and quadrotor resting where :func:`build_spec` put them."""
    q = m.qpos0.copy()
    q[idx.qpos_root:idx.qpos_root + 7] = [0.0, 0.0, stand_trunk_height_m(), 1, 0, 0, 0]
    q[idx.joint_qpos] = a1.STAND_JOINT_POSITIONS_RAD
    return q
