"""Read LCM-in-MCAP logs with the official ``mcap`` reader."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from typing import NamedTuple

from mcap.reader import make_reader
from mcap.records import Statistics


class LogMessage(NamedTuple):
    channel: str
    log_time_ns: int
    """MCAP log_time [ns]: sim time in a simulated run, the receive time on a robot."""
    data: bytes
    schema: str
    """Schema name: the LCM type's full name, or ``unknown``."""
    publish_time_ns: int = 0
    """MCAP publish_time [ns since the epoch]: when the recorder received it (wall clock)."""


def iter_lcm_messages(
    path: str | os.PathLike, channels: Iterable[str] | None = None
) -> Iterator[LogMessage]:
    """Yield every message of ``path`` in log-time order (file order among equal times)."""
    topics = list(channels) if channels is not None else None
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            yield LogMessage(
                channel.topic,
                message.log_time,
                bytes(message.data),
                schema.name if schema is not None else "",
                message.publish_time,
            )


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """All metadata records, name -> {key: value}; a repeated name keeps the last record."""
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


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
