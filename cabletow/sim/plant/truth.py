"""Ground truth of the sim plant: the true state of the bodies and the cables, the contact
forces on the feet, whether the quadrotor has landed, and whether the A1 has fallen or the
quadrotor crashed (both latch). It feeds the metrics and the observers' checks, never the
controllers (they see only :mod:`cabletow.sim.plant.sensors`).

Timing: positions and velocities are those of the current state; forces (cable tensions,
contact forces) are those that acted during the last physics step, a cable's tension
optionally averaged over a window of steps (:class:`~cabletow.sim.plant.params.TruthParams`).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from cabletow.sim import world as W
from cabletow.sim.plant.actuators import cable_direction, cable_tension, rest_length
from cabletow.sim.plant.params import FailureParams


@dataclass(frozen=True)
class BodyTruth:
    p_world: np.ndarray
    """Body frame origin (for the quadruped trunk: base link origin), world [m] (3,)."""
    quat_wxyz: np.ndarray
    """Orientation body->world [-] (4,)."""
    v_world: np.ndarray
    """Linear velocity of the body frame origin, world [m/s] (3,)."""
    omega_body: np.ndarray
    """Angular velocity, body frame [rad/s] (3,)."""


@dataclass(frozen=True)
class CableTruth:
    length_m: float
    """Straight-line distance between the cable's end sites [m]."""
    rest_length_m: float
    """Cable length L [m] (taut at L)."""
    taut: bool
    """True when the cable's limit constraint carries force."""
    tension_n: float
    """Tension magnitude [N] (>= 0; 0 when slack)."""
    force_on_robot_world_n: np.ndarray
    """Force the cable exerts on the robot, world [N] (3,) (points towards the payload)."""
    force_on_payload_world_n: np.ndarray
    """Force the cable exerts on the payload, world [N] (3,)."""
    robot_end_world_m: np.ndarray
    payload_end_world_m: np.ndarray


@dataclass(frozen=True)
class GroundTruth:
    t: float
    """Time [s]."""
    quadruped_trunk: BodyTruth
    quadruped_com_world_m: np.ndarray
    """A1 centre of mass, world [m] (3,)."""
    quadruped_com_vel_world_m_s: np.ndarray
    """A1 centre-of-mass velocity, world [m/s] (3,)."""
    quadrotor: BodyTruth
    payload: BodyTruth
    """Payload body frame (box centre)."""
    cable_quadruped: CableTruth
    cable_quadrotor: CableTruth
    foot_contact: np.ndarray
    """(4,) bool, Unitree order."""
    foot_force_world_n: np.ndarray
    """(4, 3) ground reaction force on each foot, world [N]."""
    quadrotor_landed: bool
    motor_mode: str
    """"hold" (stand-up before the first command), "normal" or "damping"."""
    added_mass_present: bool
    payload_mass_kg: float
    """Current payload mass including any added mass [kg]."""
    push_force_world_n: np.ndarray
    """Push currently acting on the A1 trunk, world [N] (3,)."""
    wind_velocity_world_m_s: np.ndarray
    wind_force_world_n: np.ndarray
    """Drag force on the quadrotor, world [N] (3,)."""
    quadruped_fell: bool
    """The A1 has fallen (trunk tilt or trunk contact, see FailureParams); latched."""
    quadrotor_crashed: bool
    """The quadrotor has flipped or hit something fast; latched."""


def body_truth(d: mujoco.MjData, qadr: int, dadr: int) -> BodyTruth:
    """True state of the free body whose joint starts at qpos address ``qadr`` and dof
    address ``dadr``."""
    return BodyTruth(
        p_world=d.qpos[qadr:qadr + 3].copy(),
        quat_wxyz=d.qpos[qadr + 3:qadr + 7].copy(),
        v_world=d.qvel[dadr:dadr + 3].copy(),
        omega_body=d.qvel[dadr + 3:dadr + 6].copy(),
    )


def cable_truth(m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex, name: str,
                kin: mujoco.MjData | None = None, mean_tension_n: float | None = None) -> CableTruth:
    """True state of cable ``name``: tension (:func:`cable_tension`, last step, or
    ``mean_tension_n``, its mean over a window of steps:
    :class:`~cabletow.sim.plant.params.TruthParams`) and force along the cable; length, ends
    and direction from ``kin`` (default ``d``), taut from the last step."""
    kin = d if kin is None else kin
    a, b, length, u = cable_direction(kin, idx, name)
    tension = cable_tension(m, d, idx, name)
    taut = tension > 0.0
    if mean_tension_n is not None:
        tension = mean_tension_n
    f = tension * u
    return CableTruth(
        length_m=length, rest_length_m=rest_length(m, idx.cable_tendons[name]),
        taut=taut, tension_n=tension, force_on_robot_world_n=f, force_on_payload_world_n=-f,
        robot_end_world_m=a, payload_end_world_m=b,
    )


class CableForceWindow:
    """Per cable, the tension of each of the last ``window_s`` of physics steps [N], whose mean
    ground truth reports (:class:`~cabletow.sim.plant.params.TruthParams`)."""

    def __init__(self, window_s: float, timestep_s: float):
        n_window = max(1, round(window_s / timestep_s))
        self._steps = {name: collections.deque(maxlen=n_window)
                       for name in (W.CABLE_QUADRUPED, W.CABLE_QUADROTOR)}

    def record(self, m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex) -> None:
        """Append this step's cable tensions."""
        for name, steps in self._steps.items():
            steps.append(cable_tension(m, d, idx, name))

    def mean(self, name: str) -> float | None:
        """Mean tension of cable ``name`` over the window [N] (None before the first step)."""
        steps = self._steps[name]
        return sum(steps) / len(steps) if steps else None


def foot_forces_world(m: mujoco.MjModel, d: mujoco.MjData, foot_geoms: np.ndarray) -> np.ndarray:
    """(4, 3) contact force from the ground on each foot (``foot_geoms``, Unitree order),
    world [N] (last step)."""
    feet = {int(g): i for i, g in enumerate(foot_geoms)}
    out = np.zeros((4, 3))
    f6 = np.zeros(6)
    for k in range(d.ncon):
        c = d.contact[k]
        if c.efc_address < 0:
            continue
        for g, sign in ((c.geom1, -1.0), (c.geom2, 1.0)):
            if g in feet:
                mujoco.mj_contactForce(m, d, k, f6)
                # contact frame rows: normal (from geom1 to geom2), tangents; force on geom2
                frame = c.frame.reshape(3, 3)
                out[feet[g]] += sign * (frame.T @ f6[:3])
    return out


def quadrotor_in_contact(d: mujoco.MjData, idx: W.WorldIndex) -> bool:
    """The quadrotor's box touches anything (last step)."""
    g = idx.quadrotor_geom
    n = d.ncon
    return bool(n and (np.any(d.contact.geom1[:n] == g) or np.any(d.contact.geom2[:n] == g)))


def quadrotor_near_surface(m: mujoco.MjModel, kin: mujoco.MjData, idx: W.WorldIndex,
                           half_height_m: float) -> bool:
    """The underside of the quadrotor's box (``half_height_m`` below its centre [m]) is within
    ``world.LANDED_DISTANCE_M`` of the surface below (a vertical ray from its centre, in the
    kinematics ``kin``)."""
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(m, kin, kin.xpos[idx.quadrotor_body].copy(),
                         np.array([0.0, 0.0, -1.0]), None, True,
                         idx.quadrotor_body, geomid)
    return bool(0.0 <= dist < half_height_m + W.LANDED_DISTANCE_M)


def latch_failures(d: mujoco.MjData, idx: W.WorldIndex, fp: FailureParams, fell: bool,
                   crashed: bool) -> tuple[bool, bool]:
    """(fell, crashed) after this step: the A1 has fallen once its trunk tilts past
    ``fall_tilt_deg`` or touches something below ``fall_check_height_m``; the quadrotor has
    crashed once it tilts past ``crash_tilt_deg`` or touches something faster than
    ``crash_speed_m_s``. Both stay True once set."""
    if not fell:
        qr = idx.qpos_root
        w, x, y, z = d.qpos[qr + 3:qr + 7]
        if 1.0 - 2.0 * (x * x + y * y) < math.cos(math.radians(fp.fall_tilt_deg)):
            fell = True
        elif d.qpos[qr + 2] < fp.fall_check_height_m and _touches(d, idx.trunk_geoms):
            fell = True
    if not crashed:
        qa, da = idx.qpos_quadrotor, idx.dof_quadrotor
        w, x, y, z = d.qpos[qa + 3:qa + 7]
        if 1.0 - 2.0 * (x * x + y * y) < math.cos(math.radians(fp.crash_tilt_deg)):
            crashed = True
        elif (np.linalg.norm(d.qvel[da:da + 3]) > fp.crash_speed_m_s
              and _touches(d, np.array([idx.quadrotor_geom]))):
            crashed = True
    return fell, crashed


def _touches(d: mujoco.MjData, geoms: np.ndarray) -> bool:
    """One of ``geoms`` is in a contact (last step)."""
    n = d.ncon
    if n == 0:
        return False
    return bool(np.isin(d.contact.geom1[:n], geoms).any()
                or np.isin(d.contact.geom2[:n], geoms).any())
