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
import json
import socket
import time
from typing import Callable, Iterable

import lcm

from cabletow import channels
from cabletow.mcaplog.writer import McapLcmWriter
from cabletow.params import to_dict as params_to_dict
from cabletow.runtime import wire
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.node import Node, to_utime
from cabletow.sim import scenarios as S
from cabletow.sim.service import SimPlantService

Hook = Callable[[int], None]


def free_udp_port() -> int:
    """A UDP port on loopback that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class ClosedLoop:
    """Plant + nodes, one process. ``run(duration_s)``; decoded messages in :attr:`log`."""

    def __init__(self, scenario: S.Scenario, nodes: Iterable[Node],
                 hooks: dict[str, tuple[Hook | None, Hook | None]] | None = None,
                 keep: Iterable[str] = (), record: str | None = None,
                 px4_bind: tuple[str, int] | None = None, px4_remote: tuple[str, int] | None = None):
        # Default: private ports, so parallel runs (and a px4_link elsewhere) cannot cross-talk.
        px4_bind = px4_bind or ("127.0.0.1", free_udp_port())
        px4_remote = px4_remote or ("127.0.0.1", free_udp_port())
        self.lc = lcm.LCM("memq://")
        if scenario.quadruped.interface != "lcm":
            raise ValueError(f"quadruped.interface={scenario.quadruped.interface} reaches the A1 through "
                             "unitree_link, a process of its own: run it with `cabletow sim`")
        self.service = SimPlantService(scenario, self.lc, lockstep=False, duration_s=scenario.duration_s,
                                       px4_bind=px4_bind, px4_remote=px4_remote)
        self.service.controllers = self._step_nodes
        self.drivers = [NodeDriver(n) for n in nodes]
        self.hooks = hooks or {}
        self._subs: dict[str, list] = {}
        for d in self.drivers:
            self._subscribe(d)
        self.keep = set(keep)
        self.log: dict[str, list] = collections.defaultdict(list)
        """Decoded messages of the ``keep`` channels, in publish order."""
        for channel in self.keep:
            self.lc.subscribe(channel, self._record).set_queue_capacity(100_000)
        self.writer: McapLcmWriter | None = None
        if record is not None:
            # The same log a multi-process run leaves (receive times are wall-clock), so the
            # summary and replay tools apply unchanged.
            params = {d.node.name: json.dumps(params_to_dict(d.node.params)) for d in self.drivers}
            self.writer = McapLcmWriter(record, {
                "cabletow.params": params,
                "cabletow.run": {"scenario": scenario.name, "duration_s": str(scenario.duration_s),
                                 "seed": str(scenario.seed), "lockstep": "true", "faults": "[]",
                                 "interrupted": "false", "runner": "closed_loop"},
                "cabletow.scenario": {k: json.dumps(v) for k, v in S.to_dict(scenario).items()},
            })
            self.lc.subscribe(".*", self._write).set_queue_capacity(100_000)

    def _record(self, channel: str, data: bytes) -> None:
        self.log[channel].append(wire.decode(data, channels.type_of(channel)))

    def _subscribe(self, d: NodeDriver) -> None:
        subs = []
        for spec in d.node.inputs:
            sub = self.lc.subscribe(spec.channel, d.on_message)
            sub.set_queue_capacity(100_000)
            subs.append(sub)
        self._subs[d.node.name] = subs

    def restart(self, name: str) -> Node:
        """Replace node ``name`` by a fresh instance with the same parameters, as a supervisor
        restarting its process does (in lockstep the plant waits for it: no sim time passes).
        The new node has no state and hears only what is published from now on."""
        from cabletow.nodes import build
        from cabletow.params import to_dict as params_to_dict
        i = next(k for k, d in enumerate(self.drivers) if d.node.name == name)
        for sub in self._subs.pop(name):
            self.lc.unsubscribe(sub)
        fresh = NodeDriver(build(name, params_to_dict(self.drivers[i].node.params)))
        self.drivers[i] = fresh
        self._subscribe(fresh)
        return fresh.node

    def _write(self, channel: str, data: bytes) -> None:
        self.writer.write(channel, data, time.time_ns(), to_utime(self.plant.time) * 1000)  # log_time: sim time
        self.writer.maybe_flush(time.monotonic())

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
        self._drain()
        if self.writer is not None and not self.writer.closed:
            self.writer.close()
        self.service.close()
