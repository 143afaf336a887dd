"""``cabletow play``: republish a log onto LCM with its original timing, for lcm-spy and live
tools."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from cabletow.mcaplog.reader import iter_lcm_messages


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
