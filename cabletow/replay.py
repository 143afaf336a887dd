"""Log replay: re-run nodes on the inputs recorded in an MCAP log and compare their outputs.

Each node is rebuilt from the parameters the run stored in the log's ``cabletow.params``
metadata, stepped at the times of its recorded outputs with the recorded inputs (through the
same :class:`~cabletow.runtime.driver.NodeDriver` selection rule the live runner uses), and
every output is compared with the recorded one field by field, floats within the declared
:data:`~cabletow.replay_compare.FLOAT_TOLERANCE` (a log replays on another CPU or package
release). The first mismatch is reported with the fields that differ and by how much.
"""

from __future__ import annotations

import collections
import json
from dataclasses import dataclass, field
from typing import Iterator

from cabletow import channels, nodes
from cabletow.mcaplog.reader import iter_lcm_messages, read_metadata
from cabletow.replay_compare import FLOAT_TOLERANCE, Tolerance, differences
from cabletow.runtime import wire
from cabletow.runtime.driver import NodeDriver

PARAMS_METADATA = "cabletow.params"
"""MCAP metadata record: node name -> JSON of its params dataclass."""


@dataclass
class Mismatch:
    node: str
    channel: str
    utime: int
    index: int
    detail: str

    def __str__(self) -> str:
        return (f"{self.node}: output #{self.index} on {self.channel} at t={self.utime / 1e6:.6f}s "
                f"differs from the log:\n{self.detail}")


@dataclass
class NodeReplay:
    node: str
    steps: int = 0
    compared: int = 0
    mismatches: list[Mismatch] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.compared > 0 and not self.mismatches


def read_log(path: str) -> tuple[list[tuple[str, bytes]], dict[str, dict[str, str]]]:
    """All messages (channel, payload) in log order, and the metadata records."""
    out = [(m.channel, m.data) for m in iter_lcm_messages(path)]
    try:
        meta = read_metadata(path)
    except Exception:  # noqa: BLE001 - a log without a summary has no metadata index
        meta = {}
    return out, meta


def replay_node(name: str, log: list[tuple[str, bytes]], params_json: str | None,
                tolerance: Tolerance = FLOAT_TOLERANCE) -> NodeReplay:
    """Feed the node its recorded inputs in log (arrival) order and step it where the log shows
    its outputs: at the first recorded output of each utime, with every input recorded before
    it. Arrival order matters: a sensor stamped with the time it is valid for (odometry with
    latency) reached the node later than its utime says."""
    params = json.loads(params_json) if params_json else None
    node = nodes.build(name, params)
    driver = NodeDriver(node)
    result = NodeReplay(name)
    inputs = set(driver.inputs)
    outputs = set(node.outputs)
    # (kind, utime, channel, data) in log order; kind "in" = an input, "out" = a recorded output.
    events: list[tuple[str, int, str, bytes]] = []
    for channel, data in log:
        if channel in outputs:
            try:
                msg = wire.decode(data, channels.type_of(channel), check_finite=False)
            except wire.DecodeError:
                continue
            if getattr(msg, "process", name) != name:
                continue  # a shared channel (FAULT_EVENT): another process's message
            events.append(("out", int(msg.utime), channel, data))
        if channel in inputs:
            events.append(("in", 0, channel, data))
    recorded: dict[int, list[tuple[str, bytes]]] = collections.defaultdict(list)
    order: list[int] = []
    for kind, utime, channel, data in events:
        if kind == "out":
            if utime not in recorded:
                order.append(utime)
            recorded[utime].append((channel, data))
    pending = iter(events)
    counters: dict[str, int] = collections.defaultdict(int)
    for utime in order:
        # deliver every input recorded before this step's first output
        for kind, u, channel, data in pending:
            if kind == "out":
                if u == utime:
                    break
                continue
            driver.on_message(channel, data)
        produced = driver.step(utime)
        result.steps += 1
        for (ch_a, data_a), (ch_b, data_b) in zip(produced, recorded[utime]):
            result.compared += 1
            idx = counters[ch_b]
            counters[ch_b] += 1
            if ch_a != ch_b:
                result.mismatches.append(Mismatch(name, ch_b, utime, idx, f"  channel {ch_a} != {ch_b}"))
            elif diffs := differences(data_a, data_b, ch_b, tolerance):
                result.mismatches.append(Mismatch(name, ch_b, utime, idx, "\n".join(map(str, diffs))))
        if len(produced) != len(recorded[utime]):
            result.mismatches.append(Mismatch(name, "*", utime, result.steps,
                                              f"  replay produced {len(produced)} messages, log has {len(recorded[utime])}"))
        if result.mismatches:
            break
    return result


def nodes_in_log(meta: dict[str, dict[str, str]]) -> list[str]:
    """Nodes of the log that can be replayed from it (a node whose inputs are not all in the
    log says ``replayable = False``)."""
    out = []
    for name in sorted(meta.get(PARAMS_METADATA, {})):
        if name in nodes.REGISTRY and getattr(_node_class(name), "replayable", True):
            out.append(name)
    return out


def _node_class(name: str) -> type:
    import importlib
    entry = nodes.REGISTRY[name]
    return getattr(importlib.import_module(entry.module), entry.node_class)


def replay(path: str, only: list[str] | None = None) -> Iterator[NodeReplay]:
    log, meta = read_log(path)
    params = meta.get(PARAMS_METADATA, {})
    for name in only or nodes_in_log(meta):
        yield replay_node(name, log, params.get(name))
