"""Read LCM-in-MCAP logs: the one place in cabletow that parses MCAP files.

Two ways in, one for each kind of file:

* a finished file, through the official indexed reader (``mcap.reader``): messages in log-time
  order (:func:`iter_lcm_messages`), the metadata records, the summary section (:func:`summary`);
* any file, :class:`Scan`: the records one by one in file (= recording) order, with no need for
  the summary section. It reads an unfinished ``*.part`` or a truncated file up to the cut, and
  a corrupt chunk loses only its own messages, so ``log recover``, ``log info`` on an unfinished
  file and the run summary (:mod:`cabletow.summary`) read what is intact.
"""

from __future__ import annotations

import io
import os
import pathlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from cabletow.mcaplog.writer import FINGERPRINT_KEY, MESSAGE_ENCODING, SCHEMA_ENCODING
from cabletow.runtime import wire

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = 9  # opcode (1) + length (8) [bytes]


# -- finished files: the official indexed reader ----------------------------------------------

class LogMessage(NamedTuple):
    channel: str
    log_time_ns: int
    """MCAP log_time [ns]: sim time in a simulated run, the receive time on a robot."""
    data: bytes
    schema: str
    """Schema name: the LCM type's full name, or ``unknown``."""
    publish_time_ns: int = 0
    """MCAP publish_time [ns since the epoch]: when the recorder received it (wall clock)."""
    sequence: int = 0
    """MCAP sequence: the recorder's message counter."""


def iter_lcm_messages(
    path: str | os.PathLike, channels: Iterable[str] | None = None, *, log_time_order: bool = True
) -> Iterator[LogMessage]:
    """Yield every message of ``path`` (only ``channels``, if given) in log-time order (file
    order among equal times), or in file order with ``log_time_order=False``."""
    topics = list(channels) if channels is not None else None
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=log_time_order):
            yield LogMessage(
                channel.topic,
                message.log_time,
                bytes(message.data),
                schema.name if schema is not None else "",
                message.publish_time,
                message.sequence,
            )


def iter_metadata(path: str | os.PathLike) -> Iterator[tuple[str, dict[str, str]]]:
    """Every metadata record as (name, {key: value}), in file order, repeated names included."""
    with open(path, "rb") as f:
        for m in make_reader(f).iter_metadata():
            yield m.name, dict(m.metadata)


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """All metadata records, name -> {key: value}; a repeated name keeps the last record."""
    return dict(iter_metadata(path))


class ChannelSummary(NamedTuple):
    topic: str
    schema: str
    message_encoding: str
    metadata: dict[str, str]
    count: int


class LogSummary(NamedTuple):
    channels: dict[str, ChannelSummary]
    message_count: int
    start_ns: int
    end_ns: int
    chunk_count: int


def summary(path: str | os.PathLike) -> LogSummary:
    """Channels, message counts and time span from the file's summary section.

    Raises ValueError when the file has no summary (unfinished: run ``recover`` on it).
    """
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    if s is None:
        raise ValueError(f"{path}: no MCAP summary section (unfinished file? try `log recover`)")
    stats = s.statistics or Statistics(
        attachment_count=0, channel_count=len(s.channels), channel_message_counts={},
        chunk_count=len(s.chunk_indexes), message_count=0, message_end_time=0,
        message_start_time=0, metadata_count=0, schema_count=len(s.schemas),
    )
    counts = stats.channel_message_counts
    chans = {}
    for cid, ch in sorted(s.channels.items()):
        sc = s.schemas.get(ch.schema_id)
        chans[ch.topic] = ChannelSummary(
            ch.topic,
            sc.name if sc is not None else "",
            ch.message_encoding,
            dict(ch.metadata),
            counts.get(cid, 0),
        )
    return LogSummary(
        chans,
        stats.message_count,
        stats.message_start_time,
        stats.message_end_time,
        stats.chunk_count,
    )


def has_summary(path: str | os.PathLike) -> bool:
    """True for a finished MCAP file (its footer points at a readable summary)."""
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # noqa: BLE001 - every way a footer can be broken means "unfinished"
        return False


# -- any file: the tolerant record walk ---------------------------------------------------------

@dataclass
class ScanReport:
    """What a :class:`Scan` found in a possibly damaged file."""

    src: str
    source_bytes: int = 0
    good_bytes: int = 0
    """Offset just past the last complete record [bytes]."""
    complete: bool = False
    """The source had its footer (it was a finished file)."""
    chunks: int = 0
    bad_chunks: int = 0
    orphan_messages: int = 0
    """Messages whose channel record was lost (named ``_recovered_<id>``)."""
    errors: list[str] = field(default_factory=list)

    @property
    def damaged(self) -> bool:
        """Part of the file is missing: it has no footer, or a chunk or record was unreadable."""
        return not self.complete or bool(self.errors)


class Scan:
    """Walks the records of an MCAP file one by one, stopping cleanly at a truncation.

    Yields ``(schema|None, channel, message)`` for every message of every intact chunk (and of
    unchunked messages), collecting schemas, channels and metadata on the way; ``report`` says
    what was found. ``validate_crc=False`` keeps a chunk whose CRC does not match (its garbled
    payloads then fail to decode one by one instead of vanishing together).
    """

    def __init__(self, path: str | os.PathLike, report: ScanReport | None = None,
                 validate_crc: bool = True):
        self.path = pathlib.Path(path)
        self.report = report if report is not None else ScanReport(src=str(path))
        self.validate_crc = validate_crc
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

    def _chunk(self, stream: ReadDataStream) -> Iterator[tuple[Schema | None, Channel, Message]]:
        rep = self.report
        chunk = Chunk.read(stream)
        try:
            inner = breakup_chunk(chunk, validate_crc=self.validate_crc)
        except Exception as exc:  # noqa: BLE001 - corrupt chunk: drop it only
            rep.bad_chunks += 1
            rep.errors.append(f"corrupt chunk dropped: {type(exc).__name__}: {exc}")
            return
        rep.chunks += 1
        for rec in inner:
            yield from self._inner(rec)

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
                        yield from self._chunk(stream)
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
