"""Did the mission succeed, and when did each of its phases run? Read from the ground truth.

A tow mission (see the README) runs in four phases: the quadrotor's **take-off** (lift-off
to the moment it leaves its take-off column for its formation point), **form-up** (to the
first step of the tow), the **tow** (the quadruped's reference moving, from the summary's
towing phase) and the **landing** (the quadrotor leaving its towing height to touchdown).
:func:`mission_phases` finds them; :func:`succeeded` is the verdict.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

OPERATORS: dict[str, Callable[[Any, Any], bool]] = {
    "<=": operator.le, ">=": operator.ge, "==": operator.eq, "!=": operator.ne,
    "<": operator.lt, ">": operator.gt,
}


@dataclass(frozen=True)
class Criterion:
    """A summary key compared with a bound: ``Criterion("payload.final_error_m", "<=", 0.3, "<= 0.3")``
    (what a campaign's ``[criteria]`` and the report's verdict table hold)."""

    key: str
    op: str
    value: Any
    text: str

    def holds(self, summary: dict[str, Any]) -> tuple[bool, str]:
        """(passed, reason): a missing or null metric fails."""
        actual = summary.get(self.key)
        if actual is None:
            return False, f"{self.key} missing from the summary (needs {self.text})"
        try:
            ok = bool(OPERATORS[self.op](actual, self.value))
        except TypeError:
            return False, f"{self.key} = {actual!r} cannot be compared {self.text}"
        return ok, "" if ok else f"{self.key} = {_fmt(actual)} (needs {self.text})"


def _check(key: str, op: str, value: Any) -> Criterion:
    text = f"{op} {str(value).lower() if isinstance(value, bool) else value}"
    return Criterion(key, op, value, text)


MISSION_CHECKS: tuple[Criterion, ...] = (
    _check("completed", "==", True),
    _check("quadruped.fell", "==", False),
    _check("quadrotor.crashed", "==", False),
    _check("payload.final_error_m", "<=", 0.3),
    _check("quadruped.track_rms_m", "<=", 0.10),
    _check("quadrotor.formation_rms_m", "<=", 0.25),
    _check("quadruped.max_tilt_deg", "<=", 10.0),
    _check("min_separation_m", ">=", 0.5),
    _check("observer.quadrotor_relative_error", "<=", 0.35),
    _check("messages.dropped", "==", 0),
)
"""The acceptance figures every scenario is held to (the ``indoor`` scenario's: the report's
verdict table), unless :data:`SCENARIO_BOUNDS` says otherwise (and with obstacles, on the
figures of :data:`OBSTACLE_KEYS`)."""
SCENARIO_BOUNDS: dict[str, dict[str, float]] = {
    "outdoor": {"quadruped.track_rms_m": 0.15, "quadrotor.formation_rms_m": 0.35},
    "push": {"quadruped.max_tilt_deg": 25.0},
    "terrain": {"quadruped.max_tilt_deg": 15.0},
    "payload": {"quadruped.track_rms_m": 0.15},
}
"""Where a scenario is held to other bounds than ``indoor`` (the acceptance of the six scenarios:
wind and friction patches outdoors, the pushes, the blocks, the added mass)."""
OBSTACLE_CHECKS: tuple[Criterion, ...] = (_check("min_obstacle_clearance_m", ">=", 0.05),)
"""Added where the scenario has obstacles: both robots kept 5 cm from every one."""
OBSTACLE_KEYS: dict[str, str] = {"quadrotor.formation_rms_m": "quadrotor.formation_reachable_rms_m"}
"""Where the scenario has obstacles, the figure a check of :data:`MISSION_CHECKS` is made on
instead (same bound): the formation error only over the tow's samples whose formation point
p − p^d is clear of every obstacle by r_2, where (10d) lets the quadrotor be."""


def scenario_checks(summary: dict[str, Any]) -> tuple[Criterion, ...]:
    """The thresholds of the summary's scenario (``scenario``; :data:`MISSION_CHECKS` with its
    :data:`SCENARIO_BOUNDS`; where it has obstacles, on the figures of :data:`OBSTACLE_KEYS`,
    plus :data:`OBSTACLE_CHECKS`)."""
    bounds = SCENARIO_BOUNDS.get(str(summary.get("scenario")), {})
    keys = OBSTACLE_KEYS if summary.get("obstacles") else {}
    checks = tuple(_check(keys.get(c.key, c.key), c.op, bounds.get(c.key, c.value))
                   if c.key in bounds or c.key in keys else c for c in MISSION_CHECKS)
    return checks + (OBSTACLE_CHECKS if summary.get("obstacles") else ())


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else repr(v)

GOAL_TOLERANCE_M = 0.3
"""Payload distance from its goal at the end of a successful mission [m]."""
STOPPED_SPEED_M_S = 0.05
"""A robot whose speed stayed below this over the last :data:`STOPPED_WINDOW_S` has stopped [m/s]."""
STOPPED_WINDOW_S = 1.0
LIFTOFF_M = 0.05
"""Height above its start at which the quadrotor has lifted off / is still landing [m]."""
TOUCHDOWN_M = 0.3
"""The quadrotor has touched down once it is still within this height above its start (the
floor, or a block of the terrain under it) [m]."""
STILL_M = 0.005
STILL_WINDOW_S = 0.5
"""Still: moved less than :data:`STILL_M` over :data:`STILL_WINDOW_S`."""
LEAVE_COLUMN_M = 0.05
"""Horizontal distance from the lift-off point that ends the take-off [m]."""
DESCENT_M = 0.10
"""Drop below the towing height that starts the landing [m]."""
SETTLE_WINDOW_S = 0.2
SETTLE_HEIGHT_M = 0.002
"""The A1 has settled on its feet once its trunk height moves less than this over
:data:`SETTLE_WINDOW_S` [m]: tilt is measured from then on, not during the drop at start-up."""


@dataclass(frozen=True)
class Phase:
    name: str
    start_s: float | None
    end_s: float | None

    def to_dict(self) -> dict[str, float | None]:
        return {"start_s": self.start_s, "end_s": self.end_s}


def settled_at(t: np.ndarray, z: np.ndarray) -> float | None:
    """First time the trunk height ``z`` [m] stays within :data:`SETTLE_HEIGHT_M` for
    :data:`SETTLE_WINDOW_S` (None if it never does)."""
    if len(t) < 2:
        return None
    for i in range(len(t)):
        window = (t >= t[i]) & (t <= t[i] + SETTLE_WINDOW_S)
        if t[-1] < t[i] + SETTLE_WINDOW_S:
            return None
        if np.ptp(z[window]) < SETTLE_HEIGHT_M:
            return float(t[i])
    return None


def mission_phases(t: np.ndarray, quadrotor_p: np.ndarray, tow_start_s: float | None,
                   tow_end_s: float | None) -> list[Phase]:
    """The four phases from the quadrotor's ground-truth position (world [m]) at times ``t`` [s]
    and the towing phase; a phase that did not happen (yet) has None for its missing ends."""
    z0 = quadrotor_p[0, 2]
    up = np.nonzero(quadrotor_p[:, 2] > z0 + LIFTOFF_M)[0]
    liftoff = float(t[up[0]]) if up.size else None
    takeoff_end = None
    if up.size:
        xy0 = quadrotor_p[up[0], :2]
        away = np.nonzero(np.linalg.norm(quadrotor_p[up[0]:, :2] - xy0, axis=1) > LEAVE_COLUMN_M)[0]
        takeoff_end = float(t[up[0] + away[0]]) if away.size else None
    landing_start = touchdown = None
    if tow_end_s is not None:
        after = t >= tow_end_s
        if after.any():
            z_tow = quadrotor_p[after, 2][0]
            i0 = np.argmax(after)
            down = np.nonzero(quadrotor_p[i0:, 2] < z_tow - DESCENT_M)[0]
            if down.size:
                landing_start = float(t[i0 + down[0]])
                touchdown = _touchdown(t, quadrotor_p, i0 + down[0], z0)
    return [Phase("takeoff", liftoff, takeoff_end), Phase("form_up", takeoff_end, tow_start_s),
            Phase("tow", tow_start_s, tow_end_s), Phase("landing", landing_start, touchdown)]


def _touchdown(t: np.ndarray, p: np.ndarray, i_start: int, z0: float) -> float | None:
    """First time from index ``i_start`` on at which the quadrotor is low (within
    :data:`TOUCHDOWN_M` of its start height) and still for :data:`STILL_WINDOW_S`."""
    for i in np.nonzero(p[i_start:, 2] < z0 + TOUCHDOWN_M)[0] + i_start:
        j = int(np.searchsorted(t, t[i] + STILL_WINDOW_S))
        if j >= len(t):
            return None
        if np.linalg.norm(p[i:j + 1] - p[i], axis=1).max() < STILL_M:
            return float(t[i])
    return None


def stopped(t: np.ndarray, p: np.ndarray) -> bool:
    """True if the body at positions ``p`` moved slower than :data:`STOPPED_SPEED_M_S` on
    average over the last :data:`STOPPED_WINDOW_S` of the run."""
    if len(t) < 2 or t[-1] - t[0] < STOPPED_WINDOW_S:
        return False
    i = int(np.searchsorted(t, t[-1] - STOPPED_WINDOW_S))
    return bool(np.linalg.norm(p[-1] - p[i]) / (t[-1] - t[i]) < STOPPED_SPEED_M_S)


def succeeded(*, completed: bool | None, fell: bool | None, crashed: bool | None,
              payload_error_m: float | None, quadruped_stopped: bool, landed: bool) -> tuple[bool, list[str]]:
    """(verdict, what failed): the payload within :data:`GOAL_TOLERANCE_M` of its goal, both
    robots stopped, the quadrotor landed, nobody fell or crashed, the run not cut short."""
    why = []
    if not completed:
        why.append("the run did not complete")
    if fell:
        why.append("the quadruped fell")
    if crashed:
        why.append("the quadrotor crashed")
    if payload_error_m is None or not payload_error_m <= GOAL_TOLERANCE_M:
        why.append(f"payload not within {GOAL_TOLERANCE_M:g} m of its goal")
    if not quadruped_stopped:
        why.append("the quadruped had not stopped")
    if not landed:
        why.append("the quadrotor had not landed")
    return not why, why
