"""Several nodes in one process over one LCM instance (``memq://``): fast tests and sweeps.

Each tick publishes ``SIM_CLOCK`` and steps the due nodes in the given order, delivering
everything published so far before each step, so a composed run is deterministic.
"""

from __future__ import annotations

import lcm

from cabletow import msgs
from cabletow.runtime import wire
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.node import Node, to_utime


class Composition:
    def __init__(self, nodes: list[Node], url: str = "memq://", tick_s: float = 0.002):
        self.lc = lcm.LCM(url)
        self.tick_us = to_utime(tick_s)
        self.drivers = [NodeDriver(n) for n in nodes]
        self.published: list[tuple[str, bytes]] = []
        self._seq = 0
        for d in self.drivers:
            for spec in d.node.inputs:
                self.lc.subscribe(spec.channel, d.on_message).set_queue_capacity(10_000)
        self.lc.subscribe(".*", lambda c, b: self.published.append((c, b))).set_queue_capacity(100_000)

    def _drain(self) -> None:
        while self.lc.handle_timeout(0) > 0:
            pass

    def publish(self, channel: str, data: bytes) -> None:
        self.lc.publish(channel, data)
        self._drain()

    def tick(self, utime: int) -> None:
        clock = msgs.sim_clock_t()
        clock.utime, clock.seq, clock.tick_us, clock.lockstep = utime, self._seq, self.tick_us, True
        self._seq += 1
        self.publish("SIM_CLOCK", wire.encode(clock))
        for d in self.drivers:
            if d.due(utime):
                for channel, data in d.step(utime):
                    self.lc.publish(channel, data)
                self._drain()

    def run(self, duration_s: float, t0_s: float = 0.0) -> None:
        start = to_utime(t0_s)
        for k in range(int(round(duration_s * 1e6 / self.tick_us))):
            self.tick(start + k * self.tick_us)
