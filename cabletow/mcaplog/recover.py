"""``log recover``: rewrite a truncated, unfinished (``*.part``) or partly corrupt MCAP file as a
finished, indexed one, keeping everything :class:`cabletow.mcaplog.reader.Scan` finds intact."""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass, field

from mcap.records import Metadata
from mcap.writer import CompressionType, Writer

from cabletow.mcaplog.reader import Scan, ScanReport


@dataclass
class RecoverReport(ScanReport):
    """What :func:`recover` found in the source and wrote to ``dst``."""

    dst: str = ""
    messages: int = 0
    metadata: int = 0
    channels: list[str] = field(default_factory=list)
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None

    def text(self) -> str:
        lines = [
            f"{self.src} -> {self.dst or '(scan only)'}",
            f"  source: {self.source_bytes} bytes, {'finished' if self.complete else 'unfinished/truncated'}"
            f", {self.good_bytes} bytes in complete records",
            f"  recovered: {self.messages} messages on {len(self.channels)} channels, "
            f"{self.chunks} chunks ({self.bad_chunks} corrupt, dropped), {self.metadata} metadata records",
        ]
        if self.last_log_time_ns is not None and self.first_log_time_ns is not None:
            span = (self.last_log_time_ns - self.first_log_time_ns) / 1e9
            lines.append(f"  time span: {span:.3f} s")
        if self.orphan_messages:
            lines.append(f"  {self.orphan_messages} messages had lost channel records")
        lines += [f"  note: {e}" for e in self.errors]
        return "\n".join(lines)


def recover(src: str | os.PathLike, dst: str | os.PathLike, chunk_size: int = 1024 * 1024
            ) -> RecoverReport:
    """Rewrite a truncated, unfinished (``*.part``) or partly corrupt MCAP as a finished one.

    ``dst`` gets every message of every intact chunk (original log/publish times, sequences,
    channels, schemas) and every metadata record that survived, with a full index and summary.
    Written as ``dst.part`` and renamed when done.
    """
    report = RecoverReport(src=str(src), dst=str(dst))
    dst_p = pathlib.Path(dst)
    tmp = dst_p.with_name(dst_p.name + ".part")
    if tmp.resolve() == pathlib.Path(src).resolve():
        # The usual call (``recover run.mcap.part run.mcap``): never write over the source.
        tmp = dst_p.with_name(dst_p.name + ".recovering")
    with open(tmp, "wb") as out:
        w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="", library="cabletow recover")
        _copy(Scan(src, report), w, report)
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, dst_p)
    return report


def _copy(scan: Scan, w: Writer, report: RecoverReport) -> None:
    """Every record ``scan`` yields, written to ``w`` under new schema and channel ids."""
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[str, None] = {}

    def _meta(md: Metadata) -> None:
        w.add_metadata(md.name, dict(md.metadata))
        report.metadata += 1

    scan.on_metadata = _meta
    for schema, ch, msg in scan:
        cid = channel_ids.get(ch.id)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = schema_ids.get(schema.id, 0)
                if sid == 0:
                    sid = w.register_schema(schema.name, schema.encoding, schema.data)
                    schema_ids[schema.id] = sid
            cid = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            channel_ids[ch.id] = cid
            topics[ch.topic] = None
        w.add_message(cid, msg.log_time, msg.data, msg.publish_time, msg.sequence)
        report.messages += 1
        if report.first_log_time_ns is None or msg.log_time < report.first_log_time_ns:
            report.first_log_time_ns = msg.log_time
        if report.last_log_time_ns is None or msg.log_time > report.last_log_time_ns:
            report.last_log_time_ns = msg.log_time
    report.channels = list(topics)
