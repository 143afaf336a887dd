"""The robot links' figures in a run's summary, from their STATUS_<SIDE>_LINK reports.

Counters restart with a restarted link, so each is summed over the link's process ids (the
last report of each). ``link.rejected.<reason>`` adds both links: what the pair refused.
"""

from __future__ import annotations

from typing import Any

from cabletow.robot_link.datagram import Reject, SIDES

COUNTERS = ("tx_datagrams", "tx_bytes", "rx_datagrams", "republished", "peer_timeouts",
            *(f"rejected_{r.value}" for r in Reject))
GAUGES = ("rtt_ms", "loss", "peer_authenticated")
"""Figures of the last report (not summed)."""


def link_summary(values_by_process: dict[str, dict[int, dict[str, float]]]) -> dict[str, Any]:
    """``values_by_process``: link process -> pid -> its last status values."""
    out: dict[str, Any] = {}
    totals = dict.fromkeys((r.value for r in Reject), 0)
    for side in SIDES:
        process = f"{side}_link"
        by_pid = values_by_process.get(process, {})
        for name in COUNTERS:
            out[f"link.{process}.{name}"] = int(sum(v.get(name, 0.0) for v in by_pid.values())) if by_pid else None
        last = list(by_pid.values())[-1] if by_pid else {}
        for name in GAUGES:
            out[f"link.{process}.{name}"] = last.get(name)
        for r in Reject:
            totals[r.value] += out[f"link.{process}.rejected_{r.value}"] or 0
    has_links = any(values_by_process.get(f"{s}_link") for s in SIDES)
    for reason, n in totals.items():
        out[f"link.rejected.{reason}"] = n if has_links else None
    return out
