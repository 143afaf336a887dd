"""Pure mission state machine of the quadrotor:

    IDLE --start--> (arm + offboard requested; wait for both) --> TAKEOFF (climb to the
    formation height over the take-off point) --> FOLLOW (soft-formation reference (10a))
    --mission_done--> LAND (descend in place) --landed--> LANDED (disarm requested)

``MissionStateMachine.step(t, state, start, mission_done) -> MissionOutput``: the requests are
*levels* the px4_link shell keeps asserting (it owns retries); ``reference`` says which
position reference the MPC tracks. :func:`build_reference` turns that into a
:class:`~cabletow.quadrotor.reference.DesiredTrajectory`.
Losing armed/offboard in flight (PX4 failsafe) sends the machine to LANDED: it never re-arms
on its own.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from cabletow.params import param, parameters
from cabletow.quadrotor.reference import (
    DesiredTrajectory,
    ReferenceParams,
    formation_reference,
    goto_reference,
)
from cabletow.types import PredictedTrajectory, QuadrotorState


class Phase(enum.Enum):
    IDLE = "idle"
    TAKEOFF = "takeoff"
    FOLLOW = "follow"
    LAND = "land"
    LANDED = "landed"


class ReferenceMode(enum.Enum):
    NONE = "none"          # no MPC command (on the ground)
    GOTO = "goto"          # straight-line ramp start -> target (take-off, landing)
    FORMATION = "formation"


@parameters
class MissionParams:
    takeoff_height_m: float = param(1.2, "m", (0.0, 100.0))
    """Take-off target height above the take-off point (world z); quadrotor_mpc replaces it
    by the mission goal's flight height over the take-off point (at least its
    ``min_takeoff_height_m``) when the goal gives one."""
    takeoff_speed_m_s: float = param(0.5, "m/s", (0.05, 5.0))
    """Climb speed of the take-off ramp."""
    land_speed_m_s: float = param(0.3, "m/s", (0.05, 5.0))
    """Descent speed of the landing ramp."""
    ground_z_m: float = param(0.0, "m", (-100.0, 100.0))
    """Landing target height."""
    reach_tol_m: float = param(0.1, "m", (0.001, 2.0))
    """Take-off done when within this distance of the target ..."""
    reach_speed_m_s: float = param(0.2, "m/s", (0.001, 2.0))
    """... and slower than this."""
    landed_z_tol_m: float = param(0.08, "m", (0.0, 1.0))
    """Landed when within this height of ground_z_m (or PX4 reports landed)."""
    resume_min_height_m: float = param(0.3, "m", (0.0, 10.0))
    """Started (or restarted) while armed, in offboard and this high: join the flight in
    progress in FOLLOW instead of taking off again."""
    yaw_rad: float = param(0.0, "rad", (-math.pi, math.pi))
    """Fixed heading during the mission."""


@dataclass(frozen=True)
class MissionOutput:
    t: float
    phase: Phase
    reference: ReferenceMode
    start_position: np.ndarray
    """GOTO ramp start [m] (3,)."""
    target_position: np.ndarray
    """GOTO target [m] (3,)."""
    ramp_t0: float
    """Time the GOTO ramp started [s]."""
    ramp_speed_m_s: float
    request_arm: bool
    request_offboard: bool
    request_land: bool


class MissionStateMachine:
    def __init__(self, params: MissionParams | None = None) -> None:
        self.params = params or MissionParams()
        self.phase = Phase.IDLE
        self._start = np.zeros(3)
        self._target = np.zeros(3)
        self._t_ramp = 0.0
        self._speed = 0.0

    def _ramp(self, t: float, start: np.ndarray, target: np.ndarray, speed: float) -> None:
        self._start, self._target, self._t_ramp, self._speed = start.copy(), target.copy(), t, speed

    def step(self, t: float, state: QuadrotorState, start: bool, mission_done: bool) -> MissionOutput:
        """``start``: the mission asks to fly; ``mission_done``: the mission asks to land."""
        prm = self.params
        p = np.asarray(state.p_world, dtype=float)
        finite = bool(np.all(np.isfinite(p)) and np.all(np.isfinite(state.v_world)))
        speed = float(np.linalg.norm(state.v_world)) if finite else np.inf
        flying = self.phase in (Phase.TAKEOFF, Phase.FOLLOW, Phase.LAND)
        if flying and not (state.armed and state.offboard):
            self.phase = Phase.LANDED
        elif self.phase == Phase.IDLE:
            airborne = finite and p[2] - prm.ground_z_m > prm.resume_min_height_m and not state.landed
            if start and state.armed and state.offboard and airborne:
                self.phase = Phase.FOLLOW  # a restarted MPC: the quadrotor is already flying
            elif start and state.armed and state.offboard and finite:
                self.phase = Phase.TAKEOFF
                self._ramp(t, p, p + np.array([0.0, 0.0, prm.takeoff_height_m]), prm.takeoff_speed_m_s)
        elif self.phase == Phase.TAKEOFF:
            if mission_done and finite:
                self.phase = Phase.LAND
                self._ramp(t, p, np.array([p[0], p[1], prm.ground_z_m]), prm.land_speed_m_s)
            elif finite and np.linalg.norm(p - self._target) < prm.reach_tol_m and speed < prm.reach_speed_m_s:
                self.phase = Phase.FOLLOW
        elif self.phase == Phase.FOLLOW:
            if mission_done and finite:
                self.phase = Phase.LAND
                self._ramp(t, p, np.array([p[0], p[1], prm.ground_z_m]), prm.land_speed_m_s)
        elif self.phase == Phase.LAND:
            if state.landed or (finite and p[2] - prm.ground_z_m < prm.landed_z_tol_m and speed < prm.reach_speed_m_s):
                self.phase = Phase.LANDED
        ph = self.phase
        ref = {Phase.TAKEOFF: ReferenceMode.GOTO, Phase.LAND: ReferenceMode.GOTO,
               Phase.FOLLOW: ReferenceMode.FORMATION}.get(ph, ReferenceMode.NONE)
        in_air = ph in (Phase.TAKEOFF, Phase.FOLLOW, Phase.LAND)
        return MissionOutput(
            t, ph, ref, self._start.copy(), self._target.copy(), self._t_ramp, self._speed,
            request_arm=in_air or (ph == Phase.IDLE and start),
            request_offboard=in_air or (ph == Phase.IDLE and start),
            request_land=ph == Phase.LANDED,
        )


def build_reference(out: MissionOutput, t: float, state: QuadrotorState, dt: float, N: int,
                    quadruped_traj: PredictedTrajectory | None, p_d: np.ndarray,
                    tau_2: np.ndarray | None = None, fallback_position: np.ndarray | None = None,
                    yaw_rad: float = 0.0, params: ReferenceParams | None = None
                    ) -> tuple[DesiredTrajectory | None, bool]:
    """The MPC's desired trajectory for this mission output; (None, False) when no MPC command
    is wanted. The bool says whether the quadruped's trajectory was used (FORMATION only)."""
    if out.reference == ReferenceMode.GOTO:
        return goto_reference(t, dt, N, out.start_position, out.target_position, out.ramp_t0,
                              out.ramp_speed_m_s, yaw_rad, tau_2, params), False
    if out.reference == ReferenceMode.FORMATION:
        return formation_reference(quadruped_traj, p_d, t, dt, N, state, yaw_rad, tau_2, fallback_position, params)
    return None, False


__all__ = ["Phase", "ReferenceMode", "MissionParams", "MissionOutput", "MissionStateMachine", "build_reference"]
