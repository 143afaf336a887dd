"""MCAP recording of LCM traffic, and the log tools (info, recover, diff, export, play).

Files follow the LCM-in-MCAP convention: one MCAP channel per LCM channel, message encoding
``lcm``, schema encoding ``lcm`` named after the LCM type (``cabletow.msgs.low_state_t``) with
the ``.lcm`` source as data and the fingerprint in the channel metadata.
"""

from cabletow.mcaplog.reader import LogMessage, iter_lcm_messages, read_metadata, summary
from cabletow.mcaplog.writer import McapLcmWriter, part_path

__all__ = [
    "LogMessage",
    "McapLcmWriter",
    "iter_lcm_messages",
    "part_path",
    "read_metadata",
    "summary",
]
