"""The summary as text: a fixed-width two-column table, timing as one row per process, and the
faults with what the stack did about them."""

from __future__ import annotations

from collections import defaultdict
from typing import Any

_TIMING_COLUMNS = ("p50_ms", "p99_ms", "max_ms", "deadline_misses", "restarts", "fallbacks")
_FAULT_COLUMNS = ("spec", "injected_at_s", "detected_at_s", "recovered_at_s", "process", "fallback")


def format_value(v: Any) -> str:
    """One summary value as table text: ``-`` for None, yes/no, floats to 4 significant places."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != 0.0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.3e}"
        return f"{v:.4f}".rstrip("0").rstrip(".") if abs(v) < 100 else f"{v:.1f}"
    return str(v)


def format_table(summary: dict[str, Any]) -> str:
    """The summary as a fixed-width two-column table (timing as one row per process)."""
    lines: list[str] = []
    width = 44
    timing: dict[str, dict[str, Any]] = defaultdict(dict)
    for key, value in summary.items():
        if key == "faults":
            continue
        if key.startswith("timing."):
            proc, _, fld = key[len("timing."):].rpartition(".")
            timing[proc][fld] = value
            continue
        lines.append(f"{key:<{width}} {format_value(value)}")
    if timing:
        lines.append("")
        lines.append(f"{'process':<24}" + "".join(f"{c:>16}" for c in _TIMING_COLUMNS))
        for proc in sorted(timing):
            lines.append(f"{proc:<24}" + "".join(f"{format_value(timing[proc].get(c)):>16}"
                                                 for c in _TIMING_COLUMNS))
    lines.append("")
    lines += _fault_lines(summary.get("faults") or [])
    return "\n".join(lines)


def _fault_lines(faults: list[dict[str, Any]]) -> list[str]:
    if not faults:
        return ["faults: none"]
    hdr = _FAULT_COLUMNS
    lines = ["faults:", "  " + f"{hdr[0]:<32}" + "".join(f"{h:>15}" for h in hdr[1:4])
             + f"  {hdr[4]:<20} {hdr[5]}"]
    for f in faults:
        lines.append("  " + f"{str(f.get('spec')):<32}"
                     + "".join(f"{format_value(f.get(h)):>15}" for h in hdr[1:4])
                     + f"  {format_value(f.get('process')):<20} {format_value(f.get('fallback'))}")
    return lines
