"""One process's LCM bus: a lane for each channel, and the monitor that carries everything.

LCM's ``udpm`` transport hands every datagram on its group and port to every process that has
joined them, and each of those processes wakes up to read it, whether it subscribed to the
channel or not. With the sim plant, seven control processes, the recorder and the launcher on one
port, that reading was a third of the machine's CPU (``docs/timing.md``). So each channel
travels on a *lane* of its own: the same multicast group on port ``base + lane_offset(channel)``
(``base`` is the port of the URL). A process joins only the lanes it subscribes to, and the
kernel gives it nothing else.

Every message is also published on the URL's own port, the *monitor*: the recorder, lcm-spy,
``lcm-logger`` and any other LCM tool hear the whole system there, as on a single bus. A
subscription to a pattern that is not one channel (``.*``) listens there.

:class:`Bus` has the part of ``lcm.LCM``'s interface that cabletow uses (``subscribe``,
``unsubscribe``, ``publish``, ``handle_timeout``), so a runner or a service takes either.
URLs other than ``udpm://`` (``memq://`` in tests) have a single queue already: a ``Bus`` of
one of those is that one ``lcm.LCM``.
"""

from __future__ import annotations

import functools
import os
import re
import select
import urllib.parse
import zlib
from typing import Callable

import lcm

from cabletow import channels, msgs
from cabletow.runtime import wire

LANES_ENV = "CABLETOW_LCM_LANES"
"""``0`` puts every channel on the monitor alone, one port for everything as plain LCM (for a
tool that publishes to nodes on the URL itself, or to compare costs); default ``1``."""
STATUS_LANE = 1
"""Lane offset of every ``STATUS_<PROCESS>`` channel (the launcher hears them all) [-]."""
FIRST_CHANNEL_LANE = 2
"""Lane offset of the first channel of :data:`cabletow.channels.CHANNELS` [-]."""
CLOCK_LANES = {10_000: 100, 30_000: 101}
"""Tick period [us] -> lane offset of a SIM_CLOCK lane that carries only the ticks that are
multiples of it: a 100 Hz process hears 100 ticks a second, not the plant's 500. Every tick is
on SIM_CLOCK's own lane (and the monitor)."""
EXTRA_LANES = (128, 64)
"""First offset and number of the lanes of channels outside CHANNELS (tests, tools): a CRC of
the name picks one; two such channels may share a lane, which costs only wake-ups [-]."""
CLOCK = "SIM_CLOCK"
_PLAIN = re.compile(r"[A-Za-z0-9_]+")
_STATUS_PATTERN = re.compile(re.escape(channels.STATUS_PREFIX) + r"(\.\*|[A-Za-z0-9_]+)")


@functools.cache
def lane_offset(channel: str) -> int:
    """Port offset of ``channel``'s lane from the monitor's port (a clock-ordered channel: the
    lane of every SIM_CLOCK tick, one of the lanes it travels on)."""
    if channel in channels.CLOCK_ORDERED:
        return lane_offset(CLOCK)
    if channel.startswith(channels.STATUS_PREFIX):
        return STATUS_LANE
    try:
        return FIRST_CHANNEL_LANE + list(channels.CHANNELS).index(channel)
    except ValueError:
        first, count = EXTRA_LANES
        return first + zlib.crc32(channel.encode()) % count


def lane_url(url: str, offset: int) -> str | None:
    """The URL of the lane ``offset`` ports above ``url``'s (None: ``url`` has no lanes)."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "udpm" or parts.port is None:
        return None
    return parts._replace(netloc=f"{parts.hostname}:{parts.port + offset}").geturl()


def subscription_lane(pattern: str) -> int | None:
    """The lane a subscription to ``pattern`` listens on (None: the monitor). A clock-ordered
    channel is heard on the clock lane of the process (see :meth:`Bus.subscribe`)."""
    if _STATUS_PATTERN.fullmatch(pattern):
        return STATUS_LANE
    if _PLAIN.fullmatch(pattern):
        return lane_offset(pattern)
    return None


class Bus:
    """The lanes and the monitor of one LCM URL, for one process."""

    def __init__(self, url: str):
        self.url = url
        self.monitor = lcm.LCM(url)
        self.has_lanes = lane_url(url, 0) is not None and os.environ.get(LANES_ENV, "1") != "0"
        self._lanes: dict[int, lcm.LCM] = {}
        self._listening: dict[int, lcm.LCM] = {}
        """fileno -> instance with at least one subscription (what handle_timeout waits on)."""
        self._owner: dict[object, lcm.LCM] = {}
        self._clock_offset = lane_offset(CLOCK)
        """The lane of this process's SIM_CLOCK ticks: its clock-ordered channels are heard there."""
        self._clock_fd: int | None = None
        """The lane of this process's SIM_CLOCK subscription (``handle_clock_timeout`` waits on it)."""
        self._ordered_subscribed = False
        self._last_clock_utime: int | None = None
        """The newest tick this process published (the plant's), to tell a repeat."""
        self._newest_on_lane: dict[int, bytes] = {}
        """Clock lane -> the newest tick published on it (what a repeat sends again there)."""

    def _lane(self, offset: int) -> lcm.LCM:
        inst = self._lanes.get(offset)
        if inst is None:
            inst = self._lanes[offset] = lcm.LCM(lane_url(self.url, offset))
        return inst

    def _instance_for(self, pattern: str) -> lcm.LCM:
        if not self.has_lanes:
            return self.monitor
        if pattern in channels.CLOCK_ORDERED:
            self._ordered_subscribed = True
            return self._lane(self._clock_offset)
        offset = subscription_lane(pattern)
        return self.monitor if offset is None else self._lane(offset)

    def subscribe(self, pattern: str, handler: Callable[[str, bytes], None]):
        return self._subscribe_on(self._instance_for(pattern), pattern, handler)

    def _subscribe_on(self, inst: lcm.LCM, pattern: str, handler: Callable[[str, bytes], None]):
        sub = inst.subscribe(pattern, handler)
        self._owner[sub] = inst
        self._listening[inst.fileno()] = inst
        return sub

    def subscribe_clock(self, handler: Callable[[str, bytes], None], period_us: int):
        """Subscribe to the SIM_CLOCK ticks a process stepping every ``period_us`` needs: the
        lane of the longest clock period that divides it, else every tick (SIM_CLOCK's own
        lane). The clock-ordered channels are then heard on the same lane: subscribe to the
        clock before them."""
        if self._ordered_subscribed:
            raise RuntimeError("subscribe to the clock before the clock-ordered channels: they join its lane")
        if not self.has_lanes:
            return self.subscribe(CLOCK, handler)
        fitting = [p for p in CLOCK_LANES if period_us > 0 and period_us % p == 0]
        if fitting:
            self._clock_offset = CLOCK_LANES[max(fitting)]
        inst = self._lane(self._clock_offset)
        self._clock_fd = inst.fileno()
        return self._subscribe_on(inst, CLOCK, handler)

    def unsubscribe(self, sub) -> None:
        self._owner.pop(sub).unsubscribe(sub)

    def publish(self, channel: str, data: bytes) -> None:
        if not self.has_lanes:
            self.monitor.publish(channel, data)
            return
        # The monitor first: the recorder then logs every message before any process can react
        # to it, so a log's order is causal and replay gives each step the inputs it had.
        self.monitor.publish(channel, data)
        self._lane(lane_offset(channel)).publish(channel, data)
        if channel == CLOCK:
            self._publish_clock_lanes(data)
        elif channel in channels.CLOCK_ORDERED:
            for offset in CLOCK_LANES.values():
                self._lane(offset).publish(channel, data)

    def _publish_clock_lanes(self, data: bytes) -> None:
        """A tick on each clock lane whose period divides it. A tick published again (the plant
        waiting for a process that missed it) means "say your newest outputs again"
        (``LcmRunner._on_clock``): each other clock lane then repeats its own newest tick, so
        the processes on it repeat theirs too."""
        utime = wire.stamp_of(data, msgs.sim_clock_t)
        repeat = utime is not None and utime == self._last_clock_utime
        self._last_clock_utime = utime
        for period_us, offset in CLOCK_LANES.items():
            if utime is not None and utime % period_us == 0:
                self._lane(offset).publish(CLOCK, data)
                self._newest_on_lane[offset] = data
            elif repeat and offset in self._newest_on_lane:
                self._lane(offset).publish(CLOCK, self._newest_on_lane[offset])

    def handle_timeout(self, timeout_ms: int) -> int:
        """Dispatch the messages waiting on every subscribed lane, waiting up to
        ``timeout_ms`` for the first; returns how many were dispatched (0: none came)."""
        if not self.has_lanes:
            return self.monitor.handle_timeout(timeout_ms)
        if not self._listening:
            select.select([], [], [], max(timeout_ms, 0) / 1000)
            return 0
        ready, _, _ = select.select(list(self._listening), [], [], max(timeout_ms, 0) / 1000)
        for fd in ready:
            self._listening[fd].handle()
        return len(ready)

    def drain(self) -> int:
        """Dispatch every message already waiting on any lane, without waiting; returns how many."""
        n = 0
        while (k := self.handle_timeout(0)) > 0:
            n += k
        return n

    def handle_clock_timeout(self, timeout_ms: int) -> int:
        """Wait up to ``timeout_ms`` for a tick of this process's SIM_CLOCK subscription (and
        for nothing else), then dispatch whatever waits on every lane. A process between two of
        its steps wakes up for its next tick, not for each message it will read at that step:
        they wait in LCM's queues (each holds QUEUE_CAPACITY) until then."""
        if not self.has_lanes or self._clock_fd is None:
            return self.handle_timeout(timeout_ms)
        select.select([self._clock_fd], [], [], max(timeout_ms, 0) / 1000)
        return self.drain()
