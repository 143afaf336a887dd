"""The sim plant and a set of nodes in one process, stepped synchronously: closed-loop tests.

The plant service publishes a tick's sensors and clock on a ``memq://`` LCM instance, then the
nodes that are due step in the given order (each seeing everything published before it), then
the plant applies the tick's commands. Inputs are selected by the same
:class:`~cabletow.runtime.driver.NodeDriver` as in the multi-process stack, so behaviour matches
a lockstep run; only the transport differs. MAVLink between px4_link and the PX4 emulator stays
real UDP on loopback (``hooks`` give px4_link its socket work before and after its step).
"""

from __future__ import annotations

import collections
from typing import Callable, Iterable

import lcm

from cabletow import channels
from cabletow.runtime import wire
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.node import Node
from cabletow.sim import scenarios as S
from cabletow.sim.service import SimPlantService

Hook = Callable[[int], None]


class ClosedLoop:
    """Plant + nodes, one process. ``run(duration_s)``; decoded messages in :attr:`log`."""

    def __init__(self, scenario: S.Scenario, nodes: Iterable[Node],
                 hooks: dict[str, tuple[Hook | None, Hook | None]] | None = None,
                 keep: Iterable[str] = (), px4_bind: tuple[str, int] = ("127.0.0.1", 14580),
                 px4_remote: tuple[str, int] = ("127.0.0.1", 14540)):
        self.lc = lcm.LCM("memq://")
        self.service = SimPlantService(scenario, self.lc, lockstep=False, duration_s=scenario.duration_s,
                                       px4_bind=px4_bind, px4_remote=px4_remote)
        self.service.controllers = self._step_nodes
        self.drivers = [NodeDriver(n) for n in nodes]
        self.hooks = hooks or {}
        for d in self.drivers:
            for spec in d.node.inputs:
                self.lc.subscribe(spec.channel, d.on_message).set_queue_capacity(100_000)
        self.keep = set(keep)
        self.log: dict[str, list] = collections.defaultdict(list)
        """Decoded messages of the ``keep`` channels, in publish order."""
        for channel in self.keep:
            self.lc.subscribe(channel, self._record).set_queue_capacity(100_000)

    def _record(self, channel: str, data: bytes) -> None:
        self.log[channel].append(wire.decode(data, channels.type_of(channel)))

    def _drain(self) -> None:
        while self.lc.handle_timeout(0) > 0:
            pass

    def _step_nodes(self, utime: int) -> None:
        self._drain()
        for d in self.drivers:
            if not d.due(utime):
                continue
            pre, post = self.hooks.get(d.node.name, (None, None))
            if pre:
                pre(utime)
            for channel, data in d.step(utime):
                self.lc.publish(channel, data)
            if post:
                post(utime)
            self._drain()

    def driver(self, name: str) -> NodeDriver:
        return next(d for d in self.drivers if d.node.name == name)

    @property
    def plant(self):
        return self.service.plant

    def run(self, duration_s: float) -> None:
        end = self.plant.time + duration_s
        while self.plant.time < end - 1e-9:
            self.service.tick()

    def close(self) -> None:
        self.service.close()
