"""The quadruped's side of the mission: when to tow, and the reference CoM path x^d of (9a).

The quadruped knows the payload's goal (MISSION_GOAL), its own position and its own tether (its
length, and where it is tied on the trunk), but not the payload: it walks its CoM to
``payload_goal + standoff * direction``, the standoff (:func:`payload_standoff_m`) being how far
behind the CoM the payload's centre trails with the tether taut, from the tether's length, the
stance's geometry and a declared guess of where the payload's hook is. The reference is a point (the
"carrot") that moves along a path at the commanded speed, ramped by an acceleration limit, so
the MPC tracks a time-parameterised position, which is what ``track_rms_m`` measures.

States: ``wait`` (no goal, or phase 0) -> ``form_up`` (stand until the quadrotor reports,
through its predicted trajectory, that it holds its formation spot p - p^d, or a time-out
passes) -> ``tow`` -> ``arrived`` (stand). Phase 2 ("stop") ends a tow early.

The path goes around obstacles in the local obstacle map: an obstacle whose inflated circle
cuts the straight segment gets a waypoint beside it, on the side with more room.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cabletow.params import param, parameters
from cabletow.types import Obstacle, PredictedTrajectory


@parameters
class TowMissionParams:
    """When to tow, and how the reference point moves."""

    tether_length_m: float = param(1.0, "m", (0.3, 10.0))
    """Length L of the tether the quadruped tows with (taut at L); the sim's cable is this long
    by default, and ``--set cable.quadruped.length`` sets both."""
    payload_hook_height_m: float = param(0.10, "m", (0.0, 2.0))
    """Height of the payload's hook (where the tether is tied) above the ground; the payload is
    unknown, so a guess: the standoff moves by dz / sqrt(L^2 - dz^2) (≈ 0.27 at L = 1 m, 0.22
    at 1.2 m) per metre of error, dz the tow site's height above the hook. Default: the sim's
    payload, hook at mid-height of its 0.20 m box (``sim.world.PayloadParams``)."""
    payload_hook_ahead_m: float = param(0.15, "m", (0.0, 2.0))
    """Horizontal distance from the payload's centre (the point MISSION_GOAL places) forward to
    its hook; an error here moves the payload's end point one for one. Default: the sim's
    payload, hook on the front face of its 0.30 m box (``sim.world.PayloadParams``)."""
    formation_tolerance_m: float = param(0.05, "m", (0.0, 5.0))
    """The quadrotor counts as formed up within this distance of p - p^d (towing while it
    still closes in puts its approach into the formation error: 0.3 m at 0.35)."""
    formation_settled_tolerance_m: float = param(0.35, "m", (0.0, 5.0))
    """...or within this distance if its predicted trajectory has stopped closing in: it will
    get no closer (e.g. sagging under the payload without its observer)."""
    formation_settled_motion_m: float = param(0.02, "m", (0.0, 1.0))
    """Settled: its predicted position moves less than this over its horizon."""
    formation_timeout_s: float = param(20.0, "s", (0.0, 3600.0))
    """Tow anyway after waiting this long for the quadrotor."""
    accel_m_s2: float = param(0.25, "m/s^2", (0.01, 5.0), tunable=True)
    """Acceleration limit of the reference point."""
    arrive_tolerance_m: float = param(0.05, "m", (1e-3, 1.0))
    """Reference at the end of the path and CoM within this of it: arrived."""
    max_lead_m: float = param(0.25, "m", (0.01, 5.0))
    """The reference point waits while it is this far ahead of the CoM (a snagged payload or
    a push must not leave the robot chasing a point running away from it)."""
    obstacle_clearance_m: float = param(0.5, "m", (0.0, 5.0))
    """Distance kept from an obstacle's circle by the detour (the CoM's safe distance r_2 of
    (9d) plus room for the trailing payload cutting the corners)."""


def payload_standoff_m(params: TowMissionParams, tow_site_from_com_m: np.ndarray,
                       com_height_m: float) -> float:
    """Horizontal distance [m] from the CoM to the payload's centre with the tether taut and
    straight behind the robot, the trunk level and facing the tow direction:

        standoff = -x_s + sqrt(L^2 - dz^2) + payload_hook_ahead_m,
        dz = com_height_m + z_s - payload_hook_height_m,

    (x_s, z_s) the tow site relative to the CoM, body frame [m] (x_s < 0: behind the CoM),
    ``com_height_m`` the stance's CoM height above the ground [m]. The tether's stretch under
    the pull is left out: about 1 mm under the ~2.5 N mean pull of the ``indoor`` tow, where the
    quadrotor carries most of the payload. ValueError if the tether cannot reach the hook's
    height (L <= |dz|)."""
    site = np.asarray(tow_site_from_com_m, float)
    L = params.tether_length_m
    dz = com_height_m + float(site[2]) - params.payload_hook_height_m
    if not abs(dz) < L:
        raise ValueError(f"mission.tether_length_m = {L:g} m cannot reach a payload hook {dz:.3f} m "
                         "below the tow site (mission.payload_hook_height_m)")
    return -float(site[0]) + math.sqrt(L * L - dz * dz) + params.payload_hook_ahead_m


@dataclass(frozen=True)
class Reference:
    p_xy: np.ndarray
    """Reference CoM position, world [m] (2,)."""
    v_xy: np.ndarray
    """Reference CoM velocity, world [m/s] (2,)."""
    state: str
    """wait | form_up | tow | arrived."""


STATES = ("wait", "form_up", "tow", "arrived")


class TowMission:
    """The mission of one quadruped. ``tow_site_from_com_m``: the tether's attachment relative
    to the CoM standing, body frame [m] (3,); ``com_height_m``: the stance's CoM height [m];
    with the (not tunable) tether parameters they fix :attr:`standoff_m` once."""

    def __init__(self, params: TowMissionParams, tow_site_from_com_m: np.ndarray,
                 com_height_m: float) -> None:
        self.params = params
        self.standoff_m = payload_standoff_m(params, tow_site_from_com_m, com_height_m)
        """Horizontal CoM-to-payload-centre distance at the goal [m] (:func:`payload_standoff_m`)."""
        self.state = "wait"
        self._form_up_since: float | None = None
        self._path: np.ndarray | None = None
        self._s = 0.0
        self._speed = 0.0
        self._t_prev: float | None = None
        self._hold_xy: np.ndarray | None = None
        self._goal_key: tuple | None = None

    # ---------------------------------------------------------------- path
    def target_xy(self, payload_goal_xy: np.ndarray, start_xy: np.ndarray) -> np.ndarray:
        """Where the CoM must stop so the trailing payload ends at its goal [m]."""
        d = payload_goal_xy - start_xy
        dist = float(np.linalg.norm(d))
        direction = d / dist if dist > 1e-6 else np.array([1.0, 0.0])
        return payload_goal_xy + self.standoff_m * direction

    def plan_path(self, start_xy: np.ndarray, target_xy: np.ndarray,
                  obstacles: list[Obstacle] | tuple[Obstacle, ...]) -> np.ndarray:
        """Polyline start -> (two detour waypoints) -> target, (K, 2) [m].

        The obstacles whose inflated circles cut the straight corridor are passed together on
        one side (the one needing the smaller sideways offset): sideways at 45 degrees before
        the first, along them at the offset, back to the line at 45 degrees once the CoM has
        passed the last. The trailing payload follows like a trailer, cutting the corners
        inwards, which the clearance covers; the last stretch is straight along the line so
        the payload ends up behind the CoM on it."""
        start = np.asarray(start_xy, float)
        target = np.asarray(target_xy, float)
        d = target - start
        length = float(np.linalg.norm(d))
        if length < 1e-6:
            return np.array([start, target])
        u = d / length
        normal = np.array([-u[1], u[0]])
        along, side, reach = [], [], []
        for ob in obstacles:
            rel = np.asarray(ob.center_world[:2], float) - start
            s_ob, d_ob = float(rel @ u), float(rel @ normal)
            r = float(ob.radius_m) + self.params.obstacle_clearance_m
            if abs(d_ob) < r and -r < s_ob < length + r:
                along.append(s_ob)
                side.append(d_ob)
                reach.append(r)
        if not along:
            return np.array([start, target])
        along, side, reach = map(np.asarray, (along, side, reach))
        left, right = float(np.max(side + reach)), float(np.min(side - reach))
        offset = left if abs(left) < abs(right) else right
        s0 = max(float(np.min(along - reach)), abs(offset))
        s1 = max(float(np.max(along + reach)), s0)
        s2 = min(s1 + abs(offset), length)
        pts = [start, start + u * (s0 - abs(offset)), start + u * s0 + normal * offset,
               start + u * s1 + normal * offset, start + u * s2, target]
        keep = [pts[0]] + [p for a, p in zip(pts, pts[1:]) if np.linalg.norm(p - a) > 1e-6]
        return np.array(keep)

    # ---------------------------------------------------------------- update
    def update(self, t: float, p_com_xy: np.ndarray, goal, quadrotor_traj: PredictedTrajectory | None,
               p_d: np.ndarray | None, p_com_z: float,
               obstacles: list[Obstacle] | tuple[Obstacle, ...] = (),
               v_com_xy: np.ndarray | None = None) -> Reference:
        """Advance to time t [s]. ``goal``: the latest mission_goal_t (or None); ``v_com_xy``:
        the measured CoM velocity [m/s], so a tow (re)started while walking (a restarted MPC)
        begins at the robot's speed instead of braking it to zero."""
        prm = self.params
        p_com_xy = np.asarray(p_com_xy, float)
        dt = 0.0 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        if self._hold_xy is None:
            self._hold_xy = p_com_xy.copy()
        if goal is None or goal.phase == 0:
            self.state = "wait"
            return self._hold(p_com_xy)
        key = (tuple(goal.payload_goal), goal.speed)
        if key != self._goal_key and self.state in ("tow", "arrived"):
            self.state = "form_up"  # a new goal: start again from here
        self._goal_key = key
        if goal.phase == 2 and self.state == "tow":
            self.state = "arrived"
            self._hold_xy = self._point()
        if self.state == "wait":
            self.state = "form_up"
            self._form_up_since = t
            self._hold_xy = p_com_xy.copy()
        if self.state == "form_up":
            if self._form_up_since is None:
                self._form_up_since = t
            formed = self._formed(t, p_com_xy, p_com_z, quadrotor_traj, p_d)
            if formed or t - self._form_up_since >= prm.formation_timeout_s:
                start = self._hold_xy.copy()
                goal_xy = np.array(goal.payload_goal[:2], float)
                self._path = self.plan_path(start, self.target_xy(goal_xy, start), obstacles)
                self._s, self._speed = 0.0, 0.0
                if v_com_xy is not None and len(self._path) > 1:
                    seg = self._path[1] - self._path[0]
                    along = float(np.dot(v_com_xy, seg / max(float(np.linalg.norm(seg)), 1e-9)))
                    self._speed = float(np.clip(along, 0.0, max(float(goal.speed), 0.0)))
                self.state = "tow"
            else:
                return self._hold(self._hold_xy)
        if self.state == "tow":
            return self._advance(dt, float(goal.speed), p_com_xy, obstacles)
        return self._hold(self._hold_xy)

    def _formed(self, t: float, p_com_xy: np.ndarray, p_com_z: float,
                traj: PredictedTrajectory | None, p_d: np.ndarray | None) -> bool:
        if traj is None or p_d is None:
            return False
        prm = self.params
        p_q, _ = traj.at(t)
        spot = np.array([p_com_xy[0], p_com_xy[1], p_com_z]) - np.asarray(p_d, float)
        if not np.all(np.isfinite(p_q)):
            return False
        dist = float(np.linalg.norm(p_q - spot))
        if dist <= prm.formation_tolerance_m:
            return True
        moving = float(np.linalg.norm(traj.p_world[-1] - p_q))
        return dist <= prm.formation_settled_tolerance_m and moving < prm.formation_settled_motion_m

    def _hold(self, p_xy: np.ndarray) -> Reference:
        return Reference(np.asarray(p_xy, float).copy(), np.zeros(2), self.state)

    def _length(self) -> float:
        seg = np.diff(self._path, axis=0)
        return float(np.sum(np.linalg.norm(seg, axis=1)))

    def _point(self, s: float | None = None) -> np.ndarray:
        s = self._s if s is None else s
        path = self._path
        for k in range(len(path) - 1):
            seg = path[k + 1] - path[k]
            length = float(np.linalg.norm(seg))
            if s <= length or k == len(path) - 2:
                return path[k] + seg * (min(s, length) / max(length, 1e-9))
            s -= length
        return path[-1].copy()

    def _tangent(self) -> np.ndarray:
        eps = 1e-3
        a, b = self._point(max(self._s - eps, 0.0)), self._point(self._s + eps)
        d = b - a
        n = float(np.linalg.norm(d))
        return d / n if n > 1e-9 else np.zeros(2)

    def _advance(self, dt: float, speed: float, p_com_xy: np.ndarray,
                 obstacles: list[Obstacle] | tuple[Obstacle, ...]) -> Reference:
        prm = self.params
        total = self._length()
        remaining = total - self._s
        # Speed profile: accelerate to the commanded speed, brake to stop at the end.
        v_brake = math.sqrt(max(0.0, 2.0 * prm.accel_m_s2 * remaining))
        v_target = min(max(speed, 0.0), v_brake)
        if float(np.linalg.norm(self._point() - p_com_xy)) > prm.max_lead_m:
            v_target = 0.0
        dv = prm.accel_m_s2 * dt
        self._speed = float(np.clip(v_target, self._speed - dv, self._speed + dv))
        self._s = min(total, self._s + self._speed * dt)
        point = self._point()
        if self._s >= total - 1e-6:
            self._speed = 0.0
            if float(np.linalg.norm(p_com_xy - point)) <= prm.arrive_tolerance_m * 4:
                self.state = "arrived"
                self._hold_xy = point.copy()
        return Reference(point, self._tangent() * self._speed, self.state)

    @property
    def path(self) -> np.ndarray | None:
        return None if self._path is None else self._path.copy()
