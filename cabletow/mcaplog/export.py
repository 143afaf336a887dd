"""``log export``: a log as JSON-encoded MCAP (what Foxglove opens) or as an LCM event log (what
``lcm-logplayer`` plays). No standard viewer decodes LCM, hence the JSON form."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

from mcap.writer import CompressionType, Writer

from cabletow.mcaplog import reader
from cabletow.mcaplog.lcm_json import json_schema, to_dict
from cabletow.runtime import wire


@dataclass
class ExportReport:
    src: str
    dst: str
    messages: int = 0
    skipped: int = 0
    """Messages that could not be decoded (unknown type, corrupt payload)."""
    channels: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def text(self) -> str:
        s = f"{self.src} -> {self.dst}: {self.messages} messages on {len(self.channels)} channels"
        if self.skipped:
            s += f", {self.skipped} undecodable skipped"
        return "\n".join([s] + [f"  note: {e}" for e in self.errors[:20]])


def export_json(src: str | os.PathLike, dst: str | os.PathLike) -> ExportReport:
    """JSON-encoded MCAP (message encoding ``json``, schemas ``jsonschema``): Foxglove opens it.

    Channels, log/publish times and metadata are kept; an undecodable message is skipped and
    counted (an unknown-type channel is left out).
    """
    report = ExportReport(str(src), str(dst))
    channel_metadata = {t: c.metadata for t, c in reader.summary(src).channels.items()}
    schema_ids: dict[str, int] = {}
    channel_ids: dict[str, int] = {}
    with open(dst, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile="", library="cabletow export json")
        for name, record in reader.iter_metadata(src):
            w.add_metadata(name, record)
        for m in reader.iter_lcm_messages(src):
            try:
                decoded = wire.decode(m.data, check_finite=False)
            except wire.DecodeError as exc:
                report.skipped += 1
                if len(report.errors) < 100:
                    report.errors.append(f"{m.channel} at {m.log_time_ns} ns: {exc}")
                continue
            cls = type(decoded)
            cid = channel_ids.get(m.channel)
            if cid is None:
                name = wire.message_type(cls).name
                sid = schema_ids.get(name)
                if sid is None:
                    sid = w.register_schema(name, "jsonschema", json.dumps(json_schema(cls)).encode())
                    schema_ids[name] = sid
                cid = w.register_channel(m.channel, "json", sid, dict(channel_metadata.get(m.channel, {})))
                channel_ids[m.channel] = cid
                report.channels.append(m.channel)
            payload = json.dumps(to_dict(decoded), separators=(",", ":"), allow_nan=False)
            w.add_message(cid, m.log_time_ns, payload.encode(), m.publish_time_ns, m.sequence)
            report.messages += 1
        w.finish()
    return report


def export_lcmlog(src: str | os.PathLike, dst: str | os.PathLike) -> ExportReport:
    """LCM event log (``lcm-logplayer`` plays it): every message, utime = log time [µs]."""
    import lcm

    report = ExportReport(str(src), str(dst))
    seen: dict[str, None] = {}
    log = lcm.EventLog(str(dst), "w", overwrite=True)
    try:
        for m in reader.iter_lcm_messages(src):
            log.write_event(m.log_time_ns // 1000, m.channel, m.data)
            report.messages += 1
            seen[m.channel] = None
    finally:
        log.close()
    report.channels = list(seen)
    return report
