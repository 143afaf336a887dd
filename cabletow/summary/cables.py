"""Where the robots and their cables were relative to each other and to the obstacles: the two
robots' smallest separation, each robot's clearance to the boxes of the scenario, and each
cable's stretch, taut fraction and passes through an obstacle."""

from __future__ import annotations

from typing import Any

import numpy as np

from cabletow.summary.load import CABLES, LogData
from cabletow.summary.values import sample_interval_s


def box_clearance_xy(xy: np.ndarray, center: Any, size: Any) -> np.ndarray:
    """Signed x-y distance from points (N, 2) to a box footprint: > 0 outside, < 0 inside [m]."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    half = 0.5 * np.asarray(size[:2], dtype=float)
    q = np.abs(xy - np.asarray(center[:2], dtype=float)) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def segments_hit_box(a: np.ndarray, b: np.ndarray, center: Any, size: Any) -> np.ndarray:
    """Whether each segment a[i]-b[i] (N, 3) passes through a box standing on the floor
    (footprint centre x-y, full size x, y, z) [bool (N,)]: the slab test."""
    a, b = np.asarray(a, float).reshape(-1, 3), np.asarray(b, float).reshape(-1, 3)
    lo = np.array([center[0] - 0.5 * size[0], center[1] - 0.5 * size[1], 0.0])
    hi = np.array([center[0] + 0.5 * size[0], center[1] + 0.5 * size[1], size[2]])
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - a) / d, (hi - a) / d
    parallel = np.abs(d) < 1e-12
    inside_slab = (a >= lo) & (a <= hi)
    t_near = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_far = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    enter, leave = t_near.max(axis=1), t_far.min(axis=1)
    return (enter <= leave) & (leave >= 0.0) & (enter <= 1.0)


def _episodes(flags: np.ndarray) -> int:
    """Number of runs of True in a boolean series."""
    f = np.asarray(flags, dtype=bool)
    return int(f[0]) + int(np.sum(f[1:] & ~f[:-1])) if f.size else 0


def clearance_figures(d: LogData) -> dict[str, Any]:
    """Smallest distance between the robots' centres, and each robot's (and the smaller) least
    x-y clearance to an obstacle; the quadrotor counts only below the box's top [m]."""
    gt = d.gt
    qp_clear = qr_clear = None
    for ob in d.obstacles if gt else []:
        qp_clear = _least(qp_clear, box_clearance_xy(gt["quadruped.p"][:, :2], ob["center"], ob["size"]))
        below = gt["quadrotor.p"][:, 2] <= ob["size"][2]
        qr_clear = _least(qr_clear, box_clearance_xy(gt["quadrotor.p"][below, :2], ob["center"], ob["size"]))
    both = [c for c in (qp_clear, qr_clear) if c is not None]
    return {
        "min_separation_m": (float(np.nanmin(np.linalg.norm(gt["quadruped.p"] - gt["quadrotor.p"], axis=1)))
                             if gt and np.isfinite(gt["quadrotor.p"]).any()
                             and np.isfinite(gt["quadruped.p"]).any() else None),
        "obstacles": len(d.obstacles),
        "min_obstacle_clearance_m": min(both) if both else None,
        "quadruped.min_obstacle_clearance_m": qp_clear,
        "quadrotor.min_obstacle_clearance_m": qr_clear,
    }


def _least(best: float | None, clearance: np.ndarray) -> float | None:
    """The smaller of ``best`` and the least finite entry of ``clearance``."""
    c = clearance[np.isfinite(clearance)]
    if not c.size:
        return best
    v = float(c.min())
    return v if best is None else min(best, v)


def cable_figures(d: LogData, tow: np.ndarray) -> dict[str, Any]:
    """Each cable's largest stretch beyond its length over the run, the fraction of the tow it
    was taut, and the times a cable passed through an obstacle: the straight line between the
    robot's and the payload's body origins (within 0.15 m of the attachments) through a box."""
    gt, out = d.gt, {}
    for c in CABLES:
        stretch = gt[f"cable.{c}.stretch"] if gt else np.zeros(0)
        finite = stretch[np.isfinite(stretch)]
        out[f"cable.{c}.max_stretch_m"] = float(max(0.0, finite.max())) if finite.size else None
        out[f"cable.{c}.taut_fraction"] = float(np.mean(gt[f"cable.{c}.taut"][tow])) if gt and tow.any() else None
    crossing = np.zeros(gt["t"].size if gt else 0, dtype=bool)
    for ob in d.obstacles if gt else []:
        for robot in ("quadruped", "quadrotor"):
            crossing |= segments_hit_box(gt[f"{robot}.p"], gt["payload.p"], ob["center"], ob["size"])
    out["cable.obstacle_crossings"] = _episodes(crossing) if gt else None
    out["cable.obstacle_crossing_s"] = float(crossing.sum() * sample_interval_s(gt["t"])) if crossing.any() else (0.0 if gt else None)
    return out
