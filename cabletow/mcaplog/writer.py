"""Write LCM messages into an MCAP file, following the LCM-in-MCAP convention.

Each LCM channel becomes one MCAP channel (created on its first message) with
``message_encoding = "lcm"``; its schema has encoding ``"lcm"``, the LCM type's full name
(``cabletow.msgs.low_state_t``, found from the payload's 8-byte fingerprint) and the ``.lcm``
source as data; the fingerprint (hex) sits in the channel metadata under ``fingerprint``. A
payload whose fingerprint no registered type has is still recorded, under the schema
``unknown`` with empty data: nothing is lost.

The file is written as ``<path>.part`` and renamed to ``<path>`` by :meth:`McapLcmWriter.close`,
so a crash leaves a ``.part`` that :func:`cabletow.mcaplog.recover.recover` makes readable.
Chunks are zstd-compressed; :meth:`McapLcmWriter.maybe_flush` ends the current chunk and
fsyncs at least every ``flush_period_s`` of the caller's clock, so a crash loses at most that
much. Metadata records (the run's parameters, scenario) are written right after the header.
"""

from __future__ import annotations

import os
import pathlib
import threading

from mcap.writer import CompressionType, Writer

from cabletow.runtime import wire
from cabletow.mcaplog.machine import MACHINE_METADATA, machine_record

MESSAGE_ENCODING = "lcm"
SCHEMA_ENCODING = "lcm"
UNKNOWN_SCHEMA = "unknown"
FINGERPRINT_KEY = "fingerprint"
PROFILE = ""
"""MCAP profile; none is registered for LCM, so it stays empty."""

DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk before it is compressed and written [bytes]."""
DEFAULT_FLUSH_PERIOD_S = 0.5
"""Longest time between forced chunk ends + fsyncs [s] (the design asks for ≤ 1 s)."""


def part_path(path: str | os.PathLike) -> pathlib.Path:
    p = pathlib.Path(path)
    return p.with_name(p.name + ".part")


class _Fsyncer:
    """Runs ``os.fsync`` on a background thread so a slow disk never stalls the receive loop.

    ``request()`` is cheap and coalesces: at most one fsync is pending at a time.
    """

    def __init__(self, fd: int):
        self._fd = fd
        self._cv = threading.Condition()
        self._pending = False
        self._stop = False
        self.count = 0
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name="mcap-fsync", daemon=True)
        self._thread.start()

    def request(self) -> None:
        with self._cv:
            self._pending = True
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._pending and not self._stop:
                    self._cv.wait()
                if not self._pending and self._stop:
                    return
                self._pending = False
            try:
                os.fsync(self._fd)
                self.count += 1
            except OSError:
                self.errors += 1

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join()


class McapLcmWriter:
    """Records raw LCM payloads into ``<path>.part``; ``close()`` finishes and renames it.

    Args:
        path: final file name (``.mcap``); the file is ``<path>.part`` until ``close()``.
        metadata: MCAP metadata records to write first, name -> {key: value} (all str); the
            ``cabletow.machine`` record (:mod:`cabletow.mcaplog.machine`) always comes first.
        chunk_size: uncompressed chunk size before a chunk is written [bytes].
        flush_period_s: ``maybe_flush(now_s)`` forces chunk end + fsync this often [s].
        background_fsync: fsync on a helper thread (True) or inline in ``flush()``.

    Not thread-safe: call ``write``/``maybe_flush``/``flush``/``close`` from one thread.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: dict[str, dict[str, str]] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        background_fsync: bool = True,
    ):
        self.path = pathlib.Path(path)
        self.part = part_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.part, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="cabletow")
        self._flush_period_s = flush_period_s
        self._last_flush_s: float | None = None
        self._fsyncer = _Fsyncer(self._file.fileno()) if background_fsync else None
        # channel name -> [mcap channel id, next sequence, fingerprint of its first message]
        self._channels: dict[str, list] = {}
        self._schemas: dict[str, int] = {}
        self._known = wire.by_fingerprint()
        self.messages = 0
        self.unknown_type = 0
        """Messages whose fingerprint matched no registered type (recorded as ``unknown``)."""
        self.type_changes = 0
        """Messages whose fingerprint differs from their channel's first message."""
        self.flushes = 0
        self.closed = False
        for name, data in {MACHINE_METADATA: machine_record(), **(metadata or {})}.items():
            self.add_metadata(name, data)
        self.flush()

    # -- writing ----------------------------------------------------------------------------
    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add one MCAP metadata record (written immediately, after the current chunk)."""
        self._writer.add_metadata(str(name), {str(k): str(v) for k, v in data.items()})

    def _schema_id(self, fingerprint: bytes) -> int:
        mt = self._known.get(fingerprint)
        name = mt.name if mt is not None else UNKNOWN_SCHEMA
        sid = self._schemas.get(name)
        if sid is None:
            data = mt.source.encode() if mt is not None else b""
            sid = self._writer.register_schema(name=name, encoding=SCHEMA_ENCODING, data=data)
            self._schemas[name] = sid
        return sid

    def _new_channel(self, channel: str, data: bytes) -> list:
        fp = bytes(data[:8])
        if fp not in self._known:
            self.unknown_type += 1
        cid = self._writer.register_channel(
            topic=channel,
            message_encoding=MESSAGE_ENCODING,
            schema_id=self._schema_id(fp),
            metadata={FINGERPRINT_KEY: fp.hex()},
        )
        entry = [cid, 0, fp]
        self._channels[channel] = entry
        return entry

    def write(self, channel: str, data: bytes, recv_time_ns: int, log_time_ns: int | None = None) -> None:
        """Record one LCM payload received on ``channel`` at wall time ``recv_time_ns`` [ns since
        the epoch] (MCAP ``publish_time``), logged at ``log_time_ns`` (MCAP ``log_time``: the sim
        time in simulation; the receive time when None)."""
        entry = self._channels.get(channel)
        if entry is None:
            entry = self._new_channel(channel, data)
        elif data[:8] != entry[2]:
            self.type_changes += 1
        seq = entry[1]
        entry[1] = seq + 1
        log_time = recv_time_ns if log_time_ns is None else log_time_ns
        self._writer.add_message(entry[0], log_time, data, recv_time_ns, seq)
        self.messages += 1

    # -- durability -------------------------------------------------------------------------
    def flush(self) -> None:
        """End the current chunk, write it out and fsync the file."""
        self._writer.flush()
        self.flushes += 1
        if self._fsyncer is not None:
            self._fsyncer.request()
        else:
            os.fsync(self._file.fileno())

    def maybe_flush(self, now_s: float) -> bool:
        """Flush if ``flush_period_s`` has passed on the caller's clock since the last one."""
        if self._last_flush_s is None:
            self._last_flush_s = now_s
            return False
        if now_s - self._last_flush_s >= self._flush_period_s:
            self._last_flush_s = now_s
            self.flush()
            return True
        return False

    def close(self) -> pathlib.Path:
        """Finish the file (summary, index, footer), fsync it and rename ``.part`` -> path."""
        if self.closed:
            return self.path
        self.closed = True
        self._writer.finish()
        self._file.flush()
        if self._fsyncer is not None:
            self._fsyncer.close()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self.part, self.path)
        return self.path

    def __enter__(self) -> McapLcmWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def channels(self) -> list[str]:
        return list(self._channels)
