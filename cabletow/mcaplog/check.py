"""Is this file a log the tools can read? One answer, in words a user can act on.

Every ``cabletow`` command that takes a log calls :func:`check_log` first, so an empty file, a
file that is not MCAP, or a truncated or unfinished recording (a crash, ``*.part``) gives one
line saying what is wrong and what to do, never a traceback from deep in a reader.
"""

from __future__ import annotations

import os
from pathlib import Path

from cabletow.mcaplog.reader import MAGIC as MCAP_MAGIC, has_summary


class LogFileError(ValueError):
    """A log the command cannot use; the message says why and what to do."""


def check_log(path: str | os.PathLike, *, allow_unfinished: bool = False) -> None:
    """Raise :class:`LogFileError` unless ``path`` is an MCAP file with its summary (or, with
    ``allow_unfinished``, at least an MCAP file: the command scans what is intact)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise LogFileError(f"{p}: cannot read ({exc.strerror})") from None
    if not head:
        raise LogFileError(f"{p}: empty file, not an MCAP log")
    if head != MCAP_MAGIC:
        raise LogFileError(f"{p}: not an MCAP log (it does not start with the MCAP magic bytes)")
    if allow_unfinished or has_summary(p):
        return
    raise LogFileError(f"{p}: truncated or unfinished MCAP log (no summary section); "
                       f"run `cabletow log recover {p} FIXED.mcap` and use FIXED.mcap")

