"""Log replay: re-run nodes on the inputs recorded in an MCAP log and compare their outputs.

Each node is rebuilt from the parameters the run stored in the log's ``cabletow.params``
metadata, stepped at the times of its recorded outputs with the recorded inputs (through the
same :class:`~cabletow.runtime.driver.NodeDriver` selection rule the live runner uses), and
every output payload is compared with the recorded one. The first mismatch is reported with
the fields that differ.
"""

from __future__ import annotations

import collections
import json
from dataclasses import dataclass, field
from typing import Any, Iterator

from cabletow import channels, msgs, nodes
from cabletow.mcaplog.reader import iter_lcm_messages, read_metadata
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


def field_diff(a: bytes, b: bytes, channel: str) -> str:
    """Human-readable difference between two payloads of ``channel``."""
    cls = channels.type_of(channel)
    try:
        ma, mb = wire.decode(a, cls, check_finite=False), wire.decode(b, cls, check_finite=False)
    except wire.DecodeError as exc:
        return f"  (undecodable: {exc})"
    lines = []
    if cls is msgs.mavlink_frames_t:  # show the MAVLink messages that differ, not raw bytes
        from cabletow.quadrotor.px4_link import describe_frames
        fa, fb = describe_frames(bytes(ma.data)), describe_frames(bytes(mb.data))
        lines += [f"  frame {i}: replayed {a} != recorded {b}"
                  for i, (a, b) in enumerate(zip(fa, fb)) if a != b]
        if len(fa) != len(fb):
            lines.append(f"  replayed {len(fa)} frames, recorded {len(fb)}")
    for name in cls.__slots__:
        va, vb = getattr(ma, name), getattr(mb, name)
        if repr(_norm(va)) != repr(_norm(vb)):  # repr: -0.0 and 0.0 differ in the bytes too
            lines.append(f"  {name}: replayed {_short(va)} != recorded {_short(vb)}")
    return "\n".join(lines) or "  (same fields, different encoding)"


def _norm(v: Any) -> Any:
    if hasattr(v, "__slots__"):
        return tuple(_norm(getattr(v, s)) for s in v.__slots__)
    if isinstance(v, (list, tuple)):
        return tuple(_norm(x) for x in v)
    return v


def _short(v: Any) -> str:
    s = repr(_norm(v))
    return s if len(s) < 160 else s[:157] + "..."


def replay_node(name: str, log: list[tuple[str, bytes]], params_json: str | None) -> NodeReplay:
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
    boundary = set(getattr(node, "boundary_inputs", ()))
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
        for channel, data in recorded[utime]:
            if channel in boundary:  # what the node got outside LCM this step (px4_link's MAVLink)
                node.replay_feed(channel, wire.decode(data, channels.type_of(channel), check_finite=False))
        produced = driver.step(utime)
        result.steps += 1
        for (ch_a, data_a), (ch_b, data_b) in zip(produced, recorded[utime]):
            result.compared += 1
            idx = counters[ch_b]
            counters[ch_b] += 1
            if ch_a != ch_b or data_a != data_b:
                detail = field_diff(data_a, data_b, ch_b) if ch_a == ch_b else f"  channel {ch_a} != {ch_b}"
                result.mismatches.append(Mismatch(name, ch_b, utime, idx, detail))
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
