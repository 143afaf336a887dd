"""How well the robots did what they were asked: the towing phase, the payload's final error,
the quadruped's tracking of its plan and its tilt, the quadrotor's formation error to p^d, also
over only the samples where its formation point was reachable (clear of every obstacle by the
r_2 of (10d)).

Towing phase: from the first QUADRUPED_PLAN whose ``p_ref`` moved (> :data:`TOW_MOTION_M` from
the previous plan's) to the last such plan; if ``p_ref`` never moves, from the first plan to the
end of the run; with no plans at all, the whole run (``towing.source`` says which). Samples of
two channels are paired by nearest time (:func:`cabletow.summary.values.nearest`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cabletow import verdict as V
from cabletow.math import so3
from cabletow.summary.cables import box_clearance_xy
from cabletow.summary.load import LogData
from cabletow.summary.scenario import run_node_params
from cabletow.summary.values import by_time, finite, nearest, rms, sample_interval_s

TOW_MOTION_M = 1e-3
"""A plan's p_ref must move more than this from the previous plan's to count as towing [m]."""


@dataclass(frozen=True)
class Tow:
    """The towing phase and the GROUND_TRUTH samples inside it."""

    start_s: float | None
    end_s: float | None
    source: str
    mask: np.ndarray
    """Per GROUND_TRUTH sample: within [start_s, end_s] [bool]."""


def towing_phase(d: LogData) -> tuple[float | None, float | None, str]:
    """(start [s], end [s], source) of the towing phase (see the module doc)."""
    pl = d.plans
    if pl:
        t, p = pl["t"], pl["p_ref"]
        moved = np.nonzero(np.linalg.norm(np.diff(p, axis=0), axis=1) > TOW_MOTION_M)[0] + 1 \
            if len(t) > 1 else np.zeros(0, dtype=int)
        if moved.size:
            return float(t[moved[0]]), float(t[moved[-1]]), "plan_motion"
        end = d.sim_utime_max * 1e-6 if d.sim_utime_max is not None else float(np.max(t))
        return float(t[0]), max(float(end), float(t[0])), "first_plan"
    if d.gt:
        return float(d.gt["t"][0]), float(d.gt["t"][-1]), "whole_run"
    return None, None, "none"


def tow_window(d: LogData) -> Tow:
    start, end, source = towing_phase(d)
    mask = _in_window(d.gt["t"], start, end) if d.gt else np.zeros(0, dtype=bool)
    return Tow(start, end, source, mask)


def _in_window(t: np.ndarray, start: float | None, end: float | None) -> np.ndarray:
    if start is None or end is None:
        return np.zeros(np.asarray(t).size, dtype=bool)
    return (t >= start - 1e-9) & (t <= end + 1e-9)


def offset_at(d: LogData, t: np.ndarray) -> np.ndarray | None:
    """p^d (formation offset) in force at each time: latest MISSION_GOAL at or before t (the
    first goal before any), else the scenario's formation.offset; None if neither."""
    t = np.asarray(t, dtype=float)
    g = by_time(d.goals)
    if g:
        idx = np.clip(np.searchsorted(g["t"], t, side="right") - 1, 0, len(g["t"]) - 1)
        return g["offset"][idx]
    off = None
    if isinstance(d.scenario, dict):
        off = (d.scenario.get("formation") or {}).get("offset")
    try:
        arr = np.asarray(off, dtype=float).reshape(3)
    except (TypeError, ValueError):
        return None
    return np.tile(arr, (t.size, 1))


def phase_at(d: LogData, t: np.ndarray) -> np.ndarray | None:
    g = by_time(d.goals)
    if not g:
        return None
    idx = np.clip(np.searchsorted(g["t"], t, side="right") - 1, 0, len(g["t"]) - 1)
    return g["phase"][idx]


def payload_goal_xy(d: LogData) -> np.ndarray | None:
    """The payload's goal, world x-y [m]: the last MISSION_GOAL's, else the scenario's."""
    if d.goals:
        return by_time(d.goals)["goal"][-1][:2]
    if isinstance(d.scenario, dict) and isinstance(d.scenario.get("goal"), dict):
        gx, gy = finite(d.scenario["goal"].get("x")), finite(d.scenario["goal"].get("y"))
        if gx is not None and gy is not None:
            return np.array([gx, gy])
    return None


def tilt_deg(quat: np.ndarray) -> np.ndarray:
    """Angle between body z and world z of (N, 4) quaternions (w, x, y, z) [deg]."""
    return np.degrees(so3.tilt_rad(quat))


def roll_pitch_deg(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-Y-X Euler roll and pitch of (N, 4) quaternions (w, x, y, z) [deg]."""
    roll, pitch = so3.roll_pitch_rad(quat)
    return np.degrees(roll), np.degrees(pitch)


def fell(d: LogData) -> bool | None:
    """The quadruped fell at some point (None without ground truth)."""
    return bool(np.any(d.gt["quadruped_fell"] > 0.5)) if d.gt else None


def crashed(d: LogData) -> bool | None:
    """The quadrotor crashed at some point (None without ground truth)."""
    return bool(np.any(d.gt["quadrotor_crashed"] > 0.5)) if d.gt else None


def payload_figures(d: LogData) -> dict[str, Any]:
    """The payload's goal and its x-y distance from it at the end [m]."""
    gt, goal_xy = d.gt, payload_goal_xy(d)
    return {
        "payload.goal_x_m": goal_xy[0] if goal_xy is not None else None,
        "payload.goal_y_m": goal_xy[1] if goal_xy is not None else None,
        "payload.final_error_m": (float(np.linalg.norm(gt["payload.p"][-1][:2] - goal_xy))
                                  if gt and goal_xy is not None else None),
    }


def towing_figures(tow: Tow) -> dict[str, Any]:
    return {"towing.start_s": tow.start_s, "towing.end_s": tow.end_s, "towing.source": tow.source}


def quadruped_figures(d: LogData, tow: Tow) -> dict[str, Any]:
    """Fall, tilt from the first settling on (the drop onto the feet at start-up is not a
    gait's tilt), and the RMS x-y error of the CoM to the plan's p_ref over the tow."""
    gt = d.gt
    settled = V.settled_at(gt["t"], gt["quadruped.p"][:, 2]) if gt else None
    track, n_track = _plan_tracking(d, tow)
    return {
        "quadruped.fell": fell(d),
        "quadruped.settled_at_s": settled,
        "quadruped.max_tilt_deg": (float(np.nanmax(tilt_deg(gt["quadruped.quat"][gt["t"] >= settled])))
                                   if gt and settled is not None else None),
        "quadruped.track_rms_m": track,
        "quadruped.track_samples": n_track,
    }


def _plan_tracking(d: LogData, tow: Tow) -> tuple[float | None, int]:
    """RMS x-y distance of the quadruped's CoM to each plan's p_ref in the tow, and the samples."""
    gt, pl = d.gt, d.plans
    if not (pl and gt):
        return None, 0
    pm = _in_window(pl["t"], tow.start_s, tow.end_s)
    idx, ok = nearest(gt["t"], pl["t"][pm])
    if not ok.any():
        return None, 0
    err = np.linalg.norm(gt["quadruped_com.p"][idx[ok], :2] - pl["p_ref"][pm][ok, :2], axis=1)
    return rms(err), int(np.isfinite(err).sum())


def quadrotor_figures(d: LogData, tow: Tow) -> dict[str, Any]:
    """Crash, the mass used for the observer figures, and the RMS error to p^d during the tow
    (formation; also over only the samples whose formation point (10d) lets the quadrotor reach,
    and the tow time it did not) and after it while the mission holds the formation (hover)."""
    form = reachable = unreachable_s = hover = None
    f = _formation(d)
    if f is not None:
        err, point = f
        inside = (within_obstacle_margin(point[:, :2], d.obstacles, obstacle_r2_m(d)) if d.obstacles
                  else np.zeros(err.size, dtype=bool)) & tow.mask
        if tow.mask.any():
            form, reachable = rms(err[tow.mask]), rms(err[tow.mask & ~inside])
            unreachable_s = float(np.count_nonzero(inside) * sample_interval_s(d.gt["t"]))
        hover = _hover_rms(d, tow, err)
    return {
        "quadrotor.crashed": crashed(d),
        "quadrotor.mass_kg": d.quadrotor_mass_kg,
        "quadrotor.mass_source": d.quadrotor_mass_source,
        "quadrotor.formation_rms_m": form,
        "quadrotor.formation_reachable_rms_m": reachable,
        "quadrotor.formation_unreachable_s": unreachable_s,
        "quadrotor.hover_rms_m": hover,
    }


def _formation(d: LogData) -> tuple[np.ndarray, np.ndarray] | None:
    """Per GROUND_TRUTH sample: the formation error |p − p^q − p^d| of (10a) [m] and the
    formation point p − p^d (N, 3) [m], p the quadruped's CoM; None without truth or p^d."""
    gt = d.gt
    off = offset_at(d, gt["t"]) if gt else None
    if off is None:
        return None
    point = gt["quadruped_com.p"] - off
    return np.linalg.norm(point - gt["quadrotor.p"], axis=1), point


def _hover_rms(d: LogData, tow: Tow, err: np.ndarray) -> float | None:
    """RMS of the formation error after the tow while the mission still asks for formation."""
    t = d.gt["t"]
    after = (t > tow.end_s + 1e-9) if tow.end_s is not None else np.zeros_like(tow.mask)
    ph = phase_at(d, t)
    if ph is not None:
        after &= ph == 1
    return rms(err[after]) if after.any() else None


def within_obstacle_margin(xy: np.ndarray, obstacles: list[dict[str, Any]], r2_m: float) -> np.ndarray:
    """Per point (N, 2) world x-y [m]: closer than ``r2_m`` to an obstacle's footprint, where
    (10d) keeps the quadrotor out [bool (N,)].

    (10d) holds the quadrotor ``r2_m`` beyond each obstacle's edge in x-y at any height (a
    vertical cylinder), so the distance here is horizontal too and the obstacle's height plays no
    part. It is taken to the scenario's true boxes (``LogData.obstacles``): the MPC's circles
    are the obstacle map's, each enclosing the points it was built from plus a margin, so they
    reach beyond the box and a point counted reachable here may still be one the MPC kept the
    quadrotor from (the strict side for the figure over the reachable samples)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    inside = np.zeros(xy.shape[0], dtype=bool)
    for ob in obstacles:
        inside |= box_clearance_xy(xy, ob["center"], ob["size"]) < r2_m
    return inside


def obstacle_r2_m(d: LogData) -> float:
    """r_2 of (10d) [m] as the run's quadrotor MPC had it (``quadrotor_mpc`` → ``mpc`` →
    ``obstacle_r2_m`` in the log's cabletow.params), else the parameter's default."""
    mpc = (run_node_params(d.metadata, "quadrotor_mpc") or {}).get("mpc")
    r2 = finite(mpc.get("obstacle_r2_m")) if isinstance(mpc, dict) else None
    if r2 is not None:
        return r2
    from cabletow.quadrotor.mpc import QuadrotorMpcParams  # imports the QP solver: only when needed
    return QuadrotorMpcParams().obstacle_r2_m

