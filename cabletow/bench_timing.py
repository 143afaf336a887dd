"""The one way ``cabletow bench`` entries summarise a timed hot path: p50 and p99 of the samples
(CONTRACTS.md "Benchmark JSON"), after a warm-up that fills caches and JITs."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

SCALE = {"s": 1.0, "ms": 1e3, "us": 1e6}
"""Seconds -> the unit an entry reports in."""


def percentiles(values: Sequence[float]) -> tuple[float, float]:
    """(p50, p99) of ``values`` (NaN, NaN for none)."""
    if len(values) == 0:
        return float("nan"), float("nan")
    a = np.asarray(values, dtype=float)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def summarise(samples_s: Sequence[float], unit: str = "us", warmup: int = 0, **conditions: Any) -> dict[str, Any]:
    """The entry of wall-clock ``samples_s`` [s] (the first ``warmup`` left out): p50, p99 in
    ``unit``, the number of samples, and the conditions they were measured under."""
    kept = np.asarray(samples_s[warmup:], dtype=float) * SCALE[unit]
    p50, p99 = percentiles(kept)
    return {"p50": p50, "p99": p99, "unit": unit, "samples": int(kept.size), **conditions}
