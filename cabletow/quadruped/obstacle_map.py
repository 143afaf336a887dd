"""Local obstacle list p_o ((9d), (10d)) from a lidar point cloud.

Per cloud (world-frame points (N, 3) and the sensor origin):
  1. keep finite points above the ground band (z > ground_z + ground_clearance_m), below
     max_height_m, within max_range_m of the sensor (horizontal distance);
  2. occupancy grid in x-y (cell_size_m), 8-connected components = clusters;
  3. each cluster is cut, in its principal-axis frame, into tiles no longer than
     2 max_radius_m (a wall becomes a row of circles); each tile with >= min_points points
     becomes a circle: centre = tile's bounding-box centre, radius = max distance of its points
     from the centre + margin_m (so every kept point is covered);
  4. memory: a detection replaces remembered obstacles whose centre is within merge_dist_m;
     an obstacle not seen again for memory_s is forgotten.
The obstacle's centre z is the mean height of its points (the MPC uses the x-y footprint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from cabletow.params import UNITLESS, param, parameters
from cabletow.types import Obstacle


@parameters
class ObstacleMapParams:
    """Parameters of :class:`ObstacleMap`."""

    ground_z_m: float = param(0.0, "m", (-100.0, 100.0))
    """Ground height, world z."""
    ground_clearance_m: float = param(0.06, "m", (0.0, 2.0))
    """Points lower than ground_z + this are ground."""
    max_height_m: float = param(2.0, "m", (-100.0, 100.0))
    """Points higher than this (world z) are ignored (ceilings)."""
    max_range_m: float = param(6.0, "m", (0.1, 200.0))
    """Points farther than this from the sensor (x-y) are ignored."""
    cell_size_m: float = param(0.1, "m", (0.01, 10.0))
    """Grid cell size for clustering."""
    min_points: int = param(3, UNITLESS, (1, 100000))
    """Tiles with fewer points are dropped as noise."""
    max_radius_m: float = param(0.3, "m", (0.01, 10.0))
    """Half of the longest tile: longer clusters are cut."""
    margin_m: float = param(0.05, "m", (0.0, 2.0))
    """Added to each circle's radius."""
    merge_dist_m: float = param(0.2, "m", (0.0, 10.0))
    """A new detection replaces remembered obstacles closer than this."""
    memory_s: float = param(1.0, "s", (0.0, 600.0))
    """Obstacles not re-detected for this long are forgotten."""


@dataclass
class _Tracked:
    center: np.ndarray
    radius: float
    last_seen: float


def clusters_xy(xy: np.ndarray, cell_size: float) -> np.ndarray:
    """8-connected grid clusters of 2-D points: returns a label per point (0..K-1)."""
    ij = np.floor(xy / cell_size).astype(np.int64)
    ij -= ij.min(axis=0)
    shape = tuple(ij.max(axis=0) + 1)
    grid = np.zeros(shape, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    labels, _ = ndimage.label(grid, structure=np.ones((3, 3), dtype=int))
    return labels[ij[:, 0], ij[:, 1]] - 1


def circles_of_cluster(pts: np.ndarray, params: ObstacleMapParams) -> list[Obstacle]:
    """Tile one cluster (M, 3) along its principal axes and fit a covering circle per tile."""
    xy = pts[:, 0:2]
    mean = xy.mean(axis=0)
    centred = xy - mean
    if len(pts) >= 2:
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        axes = vt if vt.shape[0] == 2 else np.eye(2)
    else:
        axes = np.eye(2)
    uv = centred @ axes.T
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    tile = 2.0 * params.max_radius_m / math.sqrt(2.0)  # a square tile fits in the circle
    n_tiles = np.maximum(np.ceil((hi - lo) / tile).astype(int), 1)
    idx = np.minimum(((uv - lo) / ((hi - lo) / n_tiles + 1e-12)).astype(int), n_tiles - 1)
    out: list[Obstacle] = []
    keys = idx[:, 0] * n_tiles[1] + idx[:, 1]
    for key in np.unique(keys):
        sel = keys == key
        if np.count_nonzero(sel) < params.min_points:
            continue
        tuv = uv[sel]
        c_uv = 0.5 * (tuv.min(axis=0) + tuv.max(axis=0))
        c_xy = mean + c_uv @ axes
        r = float(np.max(np.linalg.norm(xy[sel] - c_xy, axis=1))) + params.margin_m
        out.append(Obstacle(center_world=np.array([c_xy[0], c_xy[1], float(pts[sel, 2].mean())]),
                            radius_m=r))
    return out


def detect_obstacles(points_world: np.ndarray, sensor_origin_world: np.ndarray,
                     params: ObstacleMapParams) -> list[Obstacle]:
    """Obstacles in one cloud (no memory); see the module docstring."""
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    origin = np.asarray(sensor_origin_world, dtype=float).reshape(3)
    if not np.all(np.isfinite(origin)):
        return []
    keep = np.all(np.isfinite(pts), axis=1)
    pts = pts[keep]
    keep = (pts[:, 2] > params.ground_z_m + params.ground_clearance_m) \
        & (pts[:, 2] < params.max_height_m) \
        & (np.linalg.norm(pts[:, 0:2] - origin[0:2], axis=1) < params.max_range_m)
    pts = pts[keep]
    if len(pts) < params.min_points:
        return []
    labels = clusters_xy(pts[:, 0:2], params.cell_size_m)
    out: list[Obstacle] = []
    for k in range(int(labels.max()) + 1):
        members = pts[labels == k]
        if len(members) >= params.min_points:
            out.extend(circles_of_cluster(members, params))
    return out


class ObstacleMap:
    """Short-memory obstacle list; :meth:`update` per point cloud, time t [s] from its stamp."""

    def __init__(self, params: ObstacleMapParams = ObstacleMapParams()) -> None:
        self.params = params
        self._tracked: list[_Tracked] = []

    def update(self, t: float, points_world: np.ndarray,
               sensor_origin_world: np.ndarray) -> list[Obstacle]:
        p = self.params
        if math.isfinite(t):
            fresh = detect_obstacles(points_world, sensor_origin_world, p)
            kept = [o for o in self._tracked
                    if all(np.linalg.norm(o.center[0:2] - f.center_world[0:2]) >= p.merge_dist_m
                           for f in fresh)]
            self._tracked = kept + [_Tracked(f.center_world.copy(), f.radius_m, float(t))
                                    for f in fresh]
        return self.obstacles(t)

    def obstacles(self, t: float) -> list[Obstacle]:
        """Remembered obstacles at time t [s] (forgets those older than memory_s)."""
        if math.isfinite(t):
            self._tracked = [o for o in self._tracked if t - o.last_seen <= self.params.memory_s]
        return [Obstacle(center_world=o.center.copy(), radius_m=o.radius) for o in self._tracked]
