"""``log info``: a log's channels (type, count, rate), duration and metadata records.

A finished file is read from its summary section; an unfinished one is scanned record by record
and its counts are those of its intact chunks.
"""

from __future__ import annotations

import json
import os
import time

from cabletow.mcaplog import reader
from cabletow.mcaplog.writer import FINGERPRINT_KEY

_JSON_VALUED = ("cabletow.params", "cabletow.scenario")
"""Metadata records whose values are JSON objects (a node's params, a part of the scenario)."""


def info(path: str | os.PathLike) -> dict:
    """Channels (type, count, rate), duration and metadata of a log.

    A finished file is read from its summary; an unfinished one is scanned record by record
    (``"complete": False``) and counts are those of its intact chunks.
    """
    complete = reader.has_summary(path)
    d = _from_summary(path) if complete else _from_scan(path)
    chans, spans = d.pop("channels"), d.pop("spans")
    for topic, c in chans.items():
        lo, hi = spans.get(topic, (0, 0))
        c["rate_hz"] = (c["count"] - 1) / ((hi - lo) / 1e9) if c["count"] > 1 and hi > lo else 0.0
    total, start, end = d["messages"], d["start_ns"], d["end_ns"]
    duration = (end - start) / 1e9 if total and start is not None and end is not None else 0.0
    return {
        "path": str(path),
        "complete": complete,
        "bytes": os.path.getsize(path),
        "messages": total,
        "chunks": d["chunks"],
        "start_ns": start or 0,
        "end_ns": end or 0,
        "duration_s": duration,
        "channels": chans,
        "metadata": d["metadata"],
        "notes": d["notes"],
    }


def _channel_row(schema: str, encoding: str, metadata: dict[str, str], count: int) -> dict:
    return {"type": schema, "encoding": encoding, "fingerprint": metadata.get(FINGERPRINT_KEY, ""),
            "count": count}


def _from_summary(path: str | os.PathLike) -> dict:
    """Counts and span from the summary section, per-channel spans from one pass over the index."""
    s = reader.summary(path)
    chans = {t: _channel_row(c.schema, c.message_encoding, c.metadata, c.count) for t, c in s.channels.items()}
    total = s.message_count
    spans = _channel_spans(path) if total and s.chunk_count else {}
    return {"channels": chans, "spans": spans, "messages": total, "start_ns": s.start_ns,
            "end_ns": s.end_ns, "chunks": s.chunk_count, "metadata": reader.read_metadata(path), "notes": []}


def _from_scan(path: str | os.PathLike) -> dict:
    """The same figures from the intact records of an unfinished file."""
    scan = reader.Scan(path)
    chans: dict[str, dict] = {}
    spans: dict[str, tuple[int, int]] = {}
    start = end = None
    for schema, ch, msg in scan:
        c = chans.setdefault(ch.topic, _channel_row(schema.name if schema else "", ch.message_encoding,
                                                    ch.metadata, 0))
        c["count"] += 1
        t = msg.log_time
        lo, hi = spans.get(ch.topic, (t, t))
        spans[ch.topic] = (min(lo, t), max(hi, t))
        start = t if start is None else min(start, t)
        end = t if end is None else max(end, t)
    return {"channels": chans, "spans": spans, "messages": sum(c["count"] for c in chans.values()),
            "start_ns": start, "end_ns": end, "chunks": scan.report.chunks,
            "metadata": {m.name: dict(m.metadata) for m in scan.metadata}, "notes": scan.report.errors}


def _channel_spans(path: str | os.PathLike) -> dict[str, tuple[int, int]]:
    """First and last log time of each channel: one pass in file order, no decoding."""
    spans: dict[str, tuple[int, int]] = {}
    for m in reader.iter_lcm_messages(path, log_time_order=False):
        t = m.log_time_ns
        lo, hi = spans.get(m.channel, (t, t))
        spans[m.channel] = (min(lo, t), max(hi, t))
    return spans


def _flat_json(text: str) -> list[tuple[str, str]] | None:
    """[(dotted path, value)] of a JSON object, or None if ``text`` is not one."""
    try:
        obj = json.loads(text)
    except (TypeError, ValueError):
        return None
    if not isinstance(obj, dict):
        return None
    out: list[tuple[str, str]] = []

    def walk(o: dict, prefix: str) -> None:
        for key, value in o.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            else:
                out.append((f"{prefix}{key}", json.dumps(value)))
    walk(obj, "")
    return out


def format_info(d: dict) -> str:
    """Human-readable text of :func:`info`'s result."""
    state = "finished" if d["complete"] else "UNFINISHED (counts from intact chunks; `log recover` it)"
    sim_clock = d["metadata"].get("recorder", {}).get("log_time") == "sim"
    lines = [
        f"{d['path']}  ({d['bytes'] / 1e6:.2f} MB, {state})",
        f"duration {d['duration_s']:.3f} s{' of sim time' if sim_clock else ''}, {d['messages']} messages, "
        f"{d['chunks']} chunks",
    ]
    if d["start_ns"] and not sim_clock:
        t0 = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(d["start_ns"] / 1e9))
        lines.append(f"start {t0} UTC")
    if d["channels"]:
        w = max(len(t) for t in d["channels"])
        lines.append("")
        rate = "sim Hz" if sim_clock else "rate [Hz]"
        lines.append(f"{'channel':<{w}}  {'count':>8}  {rate:>9}  type")
        for topic, c in sorted(d["channels"].items()):
            lines.append(f"{topic:<{w}}  {c['count']:>8}  {c['rate_hz']:>9.1f}  {c['type']}")
    if d["metadata"]:
        lines.append("")
        lines.append("metadata:")
        for name, kv in d["metadata"].items():
            lines.append(f"  [{name}]")
            lines += _metadata_lines(name, kv)
    for n in d.get("notes", []):
        lines.append(f"note: {n}")
    return "\n".join(lines)


def _metadata_lines(name: str, kv: dict[str, str]) -> list[str]:
    """One record's keys; a process's (or a scenario part's) parameters one a line."""
    lines = []
    for k, v in kv.items():
        flat = _flat_json(v) if name in _JSON_VALUED else None
        if flat is None:
            lines.append(f"    {k} = {v}")
            continue
        lines.append(f"    {k}:")
        lines += [f"      {path} = {value}" for path, value in flat]
    return lines
