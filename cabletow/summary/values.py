"""Small numeric helpers of the summary: finite floats or None, RMS of the finite entries, the
time one sample stands for, and pairing samples of two channels by nearest time."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

MATCH_TOLERANCE_S = 0.02
"""Largest time difference accepted when pairing samples of two channels [s]."""


def finite(x: Any) -> float | None:
    """A finite Python float, or None."""
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def rms(values: np.ndarray) -> float | None:
    """RMS of the finite entries of a 1-D array (None if there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else None


def sample_interval_s(t: np.ndarray) -> float:
    """The median interval of sample times ``t`` [s]: the time one sample stands for (0 for
    fewer than two)."""
    return float(np.median(np.diff(t))) if np.size(t) > 1 else 0.0


def clean(obj: Any) -> Any:
    """Recursively turn numpy scalars into Python ones and non-finite floats into None."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return finite(obj)
    return obj


def by_time(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The columns of a channel's samples reordered by their time ``t`` (stable)."""
    if not a:
        return a
    order = np.argsort(a["t"], kind="stable")
    return {k: v[order] for k, v in a.items()}


def nearest(t_ref: np.ndarray, t_query: np.ndarray,
            tol: float = MATCH_TOLERANCE_S) -> tuple[np.ndarray, np.ndarray]:
    """For each query time, the index of the nearest ``t_ref`` (sorted) and whether it lies
    within ``tol``."""
    t_ref = np.asarray(t_ref, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    if t_ref.size == 0 or t_query.size == 0:
        return np.zeros(t_query.size, dtype=int), np.zeros(t_query.size, dtype=bool)
    i = np.searchsorted(t_ref, t_query)
    lo = np.clip(i - 1, 0, t_ref.size - 1)
    hi = np.clip(i, 0, t_ref.size - 1)
    pick = np.where(np.abs(t_ref[hi] - t_query) < np.abs(t_query - t_ref[lo]), hi, lo)
    ok = np.abs(t_ref[pick] - t_query) <= tol + 1e-9
    return pick, ok
