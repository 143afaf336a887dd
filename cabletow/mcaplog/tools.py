"""Log tools: info, recover, diff, export (JSON-encoded MCAP or LCM event log) and play.

Everything here tolerates bad records: an undecodable message is counted and skipped, a corrupt
chunk loses only its own messages, and a truncated file yields everything before the cut.
"""

from __future__ import annotations

import io
import json
import math
import os
import pathlib
import re
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from itertools import zip_longest

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from cabletow.mcaplog.check import has_summary
from cabletow.mcaplog.reader import iter_lcm_messages
from cabletow.mcaplog.writer import (
    FINGERPRINT_KEY,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
)
from cabletow.runtime import wire

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = 9  # opcode (1) + length (8) [bytes]


# -- tolerant scanning ---------------------------------------------------------------------

@dataclass
class RecoverReport:
    """What :func:`recover` (or a tolerant scan) found in a possibly damaged file."""

    src: str
    dst: str = ""
    source_bytes: int = 0
    good_bytes: int = 0
    """Offset just past the last complete record [bytes]."""
    complete: bool = False
    """The source had its footer (it was a finished file)."""
    messages: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    metadata: int = 0
    orphan_messages: int = 0
    """Messages whose channel record was lost (recorded under ``_recovered_<id>``)."""
    channels: list[str] = field(default_factory=list)
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    errors: list[str] = field(default_factory=list)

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


class _Scan:
    """Walks the records of an MCAP file one by one, stopping cleanly at a truncation.

    Yields ``(schema|None, channel, message)`` for every message of every intact chunk (and of
    unchunked messages), collecting schemas, channels and metadata on the way.
    """

    def __init__(self, path: str | os.PathLike, report: RecoverReport):
        self.path = pathlib.Path(path)
        self.report = report
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[Metadata] = []
        self.on_metadata: Callable[[Metadata], None] | None = None

    def _records(self, f: io.BufferedReader, size: int) -> Iterator[tuple[int, bytes]]:
        pos = len(MAGIC)
        while True:
            head = f.read(_RECORD_HEADER)
            if len(head) == 0:
                self.report.errors.append(f"no footer: file ends at byte {pos}")
                return
            if len(head) < _RECORD_HEADER:
                self.report.errors.append(f"truncated record header at byte {pos}")
                return
            opcode = head[0]
            length = int.from_bytes(head[1:], "little")
            if length > size - pos - _RECORD_HEADER:
                self.report.errors.append(
                    f"truncated record (opcode 0x{opcode:02x}, {length} bytes) at byte {pos}"
                )
                return
            body = f.read(length)
            pos += _RECORD_HEADER + length
            self.report.good_bytes = pos
            yield opcode, body
            if opcode == Opcode.FOOTER:
                self.report.complete = True
                return

    def _message(self, msg: Message) -> tuple[Schema | None, Channel, Message]:
        ch = self.channels.get(msg.channel_id)
        if ch is None:
            self.report.orphan_messages += 1
            mt = wire.by_fingerprint().get(bytes(msg.data[:8]))
            sid = 0
            if mt is not None:
                sid = -1 - len(self.schemas)
                self.schemas[sid] = Schema(id=sid, data=mt.source.encode(),
                                           encoding=SCHEMA_ENCODING, name=mt.name)
            ch = Channel(id=msg.channel_id, topic=f"_recovered_{msg.channel_id}",
                         message_encoding=MESSAGE_ENCODING,
                         metadata={FINGERPRINT_KEY: bytes(msg.data[:8]).hex()}, schema_id=sid)
            self.channels[msg.channel_id] = ch
        return self.schemas.get(ch.schema_id), ch, msg

    def _inner(self, rec: object) -> Iterator[tuple[Schema | None, Channel, Message]]:
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
        elif isinstance(rec, Message):
            yield self._message(rec)

    def _seed_from_summary(self) -> None:
        """A finished file repeats its schemas and channels in the summary: read them first,
        so messages whose channel record sat in a corrupt chunk keep their channel."""
        try:
            with open(self.path, "rb") as f:
                s = make_reader(f).get_summary()
        except Exception:  # noqa: BLE001 - no usable summary (truncated): scan alone
            return
        if s is not None:
            self.schemas.update(s.schemas)
            self.channels.update(s.channels)

    def __iter__(self) -> Iterator[tuple[Schema | None, Channel, Message]]:
        rep = self.report
        rep.source_bytes = self.path.stat().st_size
        self._seed_from_summary()
        with open(self.path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                rep.errors.append("not an MCAP file (bad magic)")
                return
            rep.good_bytes = len(MAGIC)
            for opcode, body in self._records(f, rep.source_bytes):  # type: ignore[arg-type]
                stream = ReadDataStream(io.BytesIO(body))
                try:
                    if opcode == Opcode.CHUNK:
                        chunk = Chunk.read(stream)
                        try:
                            inner = breakup_chunk(chunk, validate_crc=True)
                        except Exception as exc:  # noqa: BLE001 - corrupt chunk: drop it only
                            rep.bad_chunks += 1
                            rep.errors.append(f"corrupt chunk dropped: {type(exc).__name__}: {exc}")
                            continue
                        rep.chunks += 1
                        for rec in inner:
                            yield from self._inner(rec)
                    elif opcode == Opcode.SCHEMA:
                        yield from self._inner(Schema.read(stream))
                    elif opcode == Opcode.CHANNEL:
                        yield from self._inner(Channel.read(stream))
                    elif opcode == Opcode.MESSAGE:
                        yield from self._inner(Message.read(stream, len(body)))
                    elif opcode == Opcode.METADATA:
                        md = Metadata.read(stream)
                        self.metadata.append(md)
                        if self.on_metadata is not None:
                            self.on_metadata(md)
                except Exception as exc:  # noqa: BLE001 - one bad record never stops the scan
                    rep.errors.append(f"bad record (opcode 0x{opcode:02x}): {type(exc).__name__}: {exc}")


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
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[str, None] = {}
    with open(tmp, "wb") as out:
        w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="", library="cabletow recover")
        scan = _Scan(src, report)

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
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, dst_p)
    report.channels = list(topics)
    return report


# -- info ----------------------------------------------------------------------------------

def info(path: str | os.PathLike) -> dict:
    """Channels (type, count, rate), duration and metadata of a log.

    A finished file is read from its summary; an unfinished one is scanned record by record
    (``"complete": False``) and counts are those of its intact chunks.
    """
    chans: dict[str, dict] = {}
    metadata: dict[str, dict[str, str]] = {}
    start = end = None
    total = 0
    chunks = 0
    complete = has_summary(path)
    notes: list[str] = []
    if complete:
        with open(path, "rb") as f:
            r = make_reader(f)
            s = r.get_summary()
            assert s is not None
            counts = s.statistics.channel_message_counts if s.statistics else {}
            for cid, ch in sorted(s.channels.items()):
                sc = s.schemas.get(ch.schema_id)
                chans[ch.topic] = {
                    "type": sc.name if sc else "",
                    "encoding": ch.message_encoding,
                    "fingerprint": ch.metadata.get(FINGERPRINT_KEY, ""),
                    "count": counts.get(cid, 0),
                }
            if s.statistics:
                total = s.statistics.message_count
                start, end = s.statistics.message_start_time, s.statistics.message_end_time
                chunks = s.statistics.chunk_count
            metadata = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        # per-channel time spans for rates
        spans = _channel_spans(path) if total else {}
    else:
        rep = RecoverReport(src=str(path))
        scan = _Scan(path, rep)
        spans = {}
        for schema, ch, msg in scan:
            c = chans.setdefault(ch.topic, {
                "type": schema.name if schema else "",
                "encoding": ch.message_encoding,
                "fingerprint": ch.metadata.get(FINGERPRINT_KEY, ""),
                "count": 0,
            })
            c["count"] += 1
            total += 1
            t = msg.log_time
            lo, hi = spans.get(ch.topic, (t, t))
            spans[ch.topic] = (min(lo, t), max(hi, t))
            start = t if start is None else min(start, t)
            end = t if end is None else max(end, t)
        chunks = rep.chunks
        metadata = {m.name: dict(m.metadata) for m in scan.metadata}
        notes = rep.errors
    for topic, c in chans.items():
        lo, hi = spans.get(topic, (0, 0))
        c["rate_hz"] = (c["count"] - 1) / ((hi - lo) / 1e9) if c["count"] > 1 and hi > lo else 0.0
    duration = (end - start) / 1e9 if total and start is not None and end is not None else 0.0
    return {
        "path": str(path),
        "complete": complete,
        "bytes": os.path.getsize(path),
        "messages": total,
        "chunks": chunks,
        "start_ns": start or 0,
        "end_ns": end or 0,
        "duration_s": duration,
        "channels": chans,
        "metadata": metadata,
        "notes": notes,
    }


def _channel_spans(path: str | os.PathLike) -> dict[str, tuple[int, int]]:
    """First and last log time of each channel, from the chunk message indexes."""
    spans: dict[str, tuple[int, int]] = {}
    with open(path, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s is not None
        if not s.chunk_indexes:
            return spans
        # Message index records hold (log_time, offset) per channel; reading them means
        # walking the index, which iter_messages does anyway. One pass, no decoding.
        for _schema, ch, msg in r.iter_messages(log_time_order=False):
            t = msg.log_time
            lo, hi = spans.get(ch.topic, (t, t))
            spans[ch.topic] = (min(lo, t), max(hi, t))
    return spans


_JSON_VALUED = ("cabletow.params", "cabletow.scenario")
"""Metadata records whose values are JSON objects (a node's params, a part of the scenario)."""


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
            for k, v in kv.items():
                flat = _flat_json(v) if name in _JSON_VALUED else None
                if flat is None:
                    lines.append(f"    {k} = {v}")
                    continue
                lines.append(f"    {k}:")  # a process's (or a scenario part's) parameters, one a line
                lines += [f"      {path} = {value}" for path, value in flat]
    for n in d.get("notes", []):
        lines.append(f"note: {n}")
    return "\n".join(lines)


# -- diff ----------------------------------------------------------------------------------

@dataclass
class DiffResult:
    equal: bool
    a_count: int
    b_count: int
    index: int | None = None
    """Position (in log order) of the first differing message, if any."""
    message: str = ""

    def __bool__(self) -> bool:
        return self.equal


def _field_diff(a: bytes, b: bytes) -> str:
    """The first differing field of two payloads of the same type, or the first byte."""
    try:
        ma, mb = wire.decode(a, check_finite=False), wire.decode(b, check_finite=False)
    except wire.DecodeError:
        ma = mb = None
    if ma is not None and mb is not None and type(ma) is type(mb):
        for name in type(ma).__slots__:
            va, vb = _plain(getattr(ma, name)), _plain(getattr(mb, name))
            if va != vb:
                return f"field {name}: {_short(va)} != {_short(vb)}"
    if len(a) != len(b):
        return f"length {len(a)} != {len(b)} bytes"
    i = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
    return f"byte {i}: 0x{a[i]:02x} != 0x{b[i]:02x}" if i < min(len(a), len(b)) else "payloads differ"


def _short(v: object, n: int = 120) -> str:
    s = repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."


def diff(a: str | os.PathLike, b: str | os.PathLike, per_channel: bool = False) -> DiffResult:
    """Equal iff both logs hold the same channels and the same payloads in the same order.

    Order is log-time order over all channels (``per_channel=True``: each channel's own order,
    ignoring how channels interleave). Log times themselves are not compared.
    """
    ia, ib = info(a), info(b)
    ca, cb = ia["channels"], ib["channels"]
    na, nb = ia["messages"], ib["messages"]
    if set(ca) != set(cb):
        only_a = sorted(set(ca) - set(cb))
        only_b = sorted(set(cb) - set(ca))
        return DiffResult(False, na, nb, None,
                          f"channels differ: only in A {only_a}, only in B {only_b}")
    for topic in sorted(ca):
        if ca[topic]["type"] != cb[topic]["type"]:
            return DiffResult(False, na, nb, None,
                              f"channel {topic}: type {ca[topic]['type']} != {cb[topic]['type']}")
    if per_channel:
        for topic in sorted(ca):
            r = _diff_streams(iter_lcm_messages(a, [topic]), iter_lcm_messages(b, [topic]), na, nb)
            if not r.equal:
                return r
        return DiffResult(True, na, nb, None, f"equal: {na} messages")
    return _diff_streams(iter_lcm_messages(a), iter_lcm_messages(b), na, nb)


def _diff_streams(sa: Iterable, sb: Iterable, na: int, nb: int) -> DiffResult:
    n = 0
    for i, (ma, mb) in enumerate(zip_longest(sa, sb)):
        if ma is None or mb is None:
            which, other = ("A", "B") if ma is None else ("B", "A")
            extra = mb if ma is None else ma
            return DiffResult(False, na, nb, i,
                              f"message #{i}: {which} ended, {other} has more "
                              f"(next: {extra.channel} at {extra.log_time_ns} ns)")
        if ma.channel != mb.channel:
            return DiffResult(False, na, nb, i,
                              f"message #{i}: channel {ma.channel} (A) != {mb.channel} (B)")
        if ma.data != mb.data:
            return DiffResult(False, na, nb, i,
                              f"message #{i} on {ma.channel} (A t={ma.log_time_ns} ns, "
                              f"B t={mb.log_time_ns} ns): {_field_diff(ma.data, mb.data)}")
        n = i + 1
    return DiffResult(True, na, nb, None, f"equal: {n} messages")


# -- export --------------------------------------------------------------------------------

_INT_TYPES = {"int8_t", "int16_t", "int32_t", "int64_t", "byte"}


def _element_schema(tname: str) -> dict:
    if tname in _INT_TYPES:
        return {"type": "integer"}
    if tname in ("double", "float"):
        return {"type": ["number", "null"]}  # null: NaN/inf, which JSON cannot carry
    if tname == "boolean":
        return {"type": "boolean"}
    if tname == "string":
        return {"type": "string"}
    mt = wire.registry().get(tname) or wire.registry().get(f"cabletow.msgs.{tname}")
    if mt is None:
        return {}
    return _object_schema(mt.cls)


_FIELD_LINE = re.compile(r"^\s*[\w.]+\s+(\w+)\s*(?:\[[^\]]*\]\s*)*;\s*(?://\s*(.*))?$")
_COMMENT_LINE = re.compile(r"^\s*//\s*(.*)$")


def field_descriptions(source: str) -> dict[str, str]:
    """Field name -> its comment in an ``.lcm`` source (what, frame, unit: the contract), a
    comment continued on the lines below included."""
    out: dict[str, str] = {}
    last = None
    for line in source.splitlines():
        m = _FIELD_LINE.match(line)
        if m:
            last = m.group(1)
            out[last] = (m.group(2) or "").strip()
            continue
        c = _COMMENT_LINE.match(line)
        if c and last is not None and line.startswith(" " * 8):  # an indented continuation
            out[last] = f"{out[last]} {c.group(1).strip()}".strip()
        else:
            last = None
    return out


def _object_schema(cls: type) -> dict:
    props = {}
    notes = field_descriptions(wire.message_type(cls).source)
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        s = _element_schema(tname)
        for dim in reversed(dims or []):
            s = {"type": "array", "items": s}
            if isinstance(dim, int):
                s["minItems"] = s["maxItems"] = dim
        if notes.get(name):
            s = {**s, "description": notes[name]}
        props[name] = s
    return {"type": "object", "properties": props, "required": list(cls.__slots__),
            "additionalProperties": False}


def json_schema(cls: type) -> dict:
    """JSON Schema of an LCM message class, from its __slots__/__typenames__/__dimensions__."""
    s = _object_schema(cls)
    s["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    s["title"] = wire.message_type(cls).name
    if cls.__doc__:
        s["description"] = " ".join(cls.__doc__.split())
    return s


def _plain(v: object) -> object:
    """A decoded LCM value as JSON-ready Python (lists, numbers, None for non-finite)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bool, int, str)) or v is None:
        return v
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if hasattr(v, "__slots__"):
        return to_dict(v)
    return v


def to_dict(msg: object) -> dict:
    """A decoded LCM message as a dict of JSON-ready values."""
    return {name: _plain(getattr(msg, name)) for name in type(msg).__slots__}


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
    schema_ids: dict[str, int] = {}
    channel_ids: dict[str, int] = {}
    with open(dst, "wb") as out, open(src, "rb") as f:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile="", library="cabletow export json")
        r = make_reader(f)
        for md in r.iter_metadata():
            w.add_metadata(md.name, dict(md.metadata))
        for _schema, ch, msg in r.iter_messages(log_time_order=True):
            try:
                decoded = wire.decode(bytes(msg.data), check_finite=False)
            except wire.DecodeError as exc:
                report.skipped += 1
                if len(report.errors) < 100:
                    report.errors.append(f"{ch.topic} at {msg.log_time} ns: {exc}")
                continue
            cls = type(decoded)
            cid = channel_ids.get(ch.topic)
            if cid is None:
                name = wire.message_type(cls).name
                sid = schema_ids.get(name)
                if sid is None:
                    sid = w.register_schema(name, "jsonschema", json.dumps(json_schema(cls)).encode())
                    schema_ids[name] = sid
                cid = w.register_channel(ch.topic, "json", sid, dict(ch.metadata))
                channel_ids[ch.topic] = cid
                report.channels.append(ch.topic)
            payload = json.dumps(to_dict(decoded), separators=(",", ":"), allow_nan=False)
            w.add_message(cid, msg.log_time, payload.encode(), msg.publish_time, msg.sequence)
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
        for m in iter_lcm_messages(src):
            log.write_event(m.log_time_ns // 1000, m.channel, m.data)
            report.messages += 1
            seen[m.channel] = None
    finally:
        log.close()
    report.channels = list(seen)
    return report


# -- play ----------------------------------------------------------------------------------

@dataclass
class PlayReport:
    messages: int = 0
    log_span_s: float = 0.0
    wall_s: float = 0.0
    max_late_s: float = 0.0
    """Largest delay of a publish behind its scheduled time [s]."""


def play(
    path: str | os.PathLike,
    lc_url: str = "udpm://239.255.76.67:7667?ttl=0",
    speed: float = 1.0,
    channels: Iterable[str] | None = None,
    lc: object | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    progress: Callable[[int], None] | None = None,
) -> PlayReport:
    """Republish a log onto LCM with its original timing scaled by 1/``speed``.

    ``speed=0`` publishes as fast as possible. ``lc``: an existing ``lcm.LCM`` to publish on
    (e.g. a ``memq://`` instance in tests); otherwise one is opened on ``lc_url``.
    """
    if speed < 0:
        raise ValueError(f"speed must be >= 0, got {speed}")
    if lc is None:
        from cabletow.runtime.bus import Bus

        lc = Bus(lc_url)
    publish = lc.publish  # type: ignore[attr-defined]
    rep = PlayReport()
    t_wall0 = clock()
    t_log0: int | None = None
    last = 0
    for m in iter_lcm_messages(path, channels):
        if t_log0 is None:
            t_log0 = m.log_time_ns
        last = m.log_time_ns
        if speed > 0:
            target = t_wall0 + (m.log_time_ns - t_log0) / 1e9 / speed
            dt = target - clock()
            if dt > 0:
                sleep(dt)
            else:
                rep.max_late_s = max(rep.max_late_s, -dt)
        publish(m.channel, m.data)
        rep.messages += 1
        if progress is not None:
            progress(rep.messages)
    rep.log_span_s = (last - t_log0) / 1e9 if t_log0 is not None else 0.0
    rep.wall_s = clock() - t_wall0
    return rep
