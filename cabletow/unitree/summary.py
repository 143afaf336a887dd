"""unitree_link's figures in a run's summary, from its STATUS_UNITREE_LINK reports.

Counters restart with a restarted unitree_link, so each is summed over its process ids (the
last report of each). None when the run had no unitree_link (``quadruped.interface=lcm``).
"""

from __future__ import annotations

from typing import Any

COUNTERS = ("rx_datagrams", "tx_datagrams", "rejected_malformed", "rejected_implausible", "damping_entries",
            "clamped_q", "clamped_dq", "clamped_tau", "clamped_kp", "clamped_kd")


def unitree_summary(by_pid: dict[int, dict[str, float]]) -> dict[str, Any]:
    """``by_pid``: unitree_link's pid -> its last status values."""
    return {f"unitree_link.{name}": int(sum(v.get(name, 0.0) for v in by_pid.values())) if by_pid else None
            for name in COUNTERS}
