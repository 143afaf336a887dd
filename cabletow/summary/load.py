"""Read a recorded run once into :class:`LogData`: arrays of the channels the summary and the
report use, plus counters of every message.

Only the channels in :data:`DECODED_CHANNELS` (and every ``STATUS_*``) are decoded; every other
payload is checked cheaply (fingerprint, fixed encoded size) and only its ``utime``/``seq``
header read (SIM_CLOCK's ``utime`` is kept with its recorder stamp: the plant's lag). The log
is read in file (= recording) order with :class:`cabletow.mcaplog.reader.Scan`, so an
unfinished or truncated log gives what is intact.
Times are sim time [s] (message ``utime``); ``*_log_ns`` is the recorder's wall clock (MCAP
``publish_time``; ``log_time`` is the sim clock in a simulated run).
"""

from __future__ import annotations

import math
import os
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cabletow import channels, nodes
from cabletow.mcaplog.reader import Scan
from cabletow.runtime import wire
from cabletow.summary.scenario import (
    PARAMS_METADATA, SCENARIO_METADATA, obstacles_from_scenario, quadrotor_mass, run_record,
    scenario_defaults, scenario_from_metadata,
)
from cabletow.summary.values import by_time, finite

DECODED_CHANNELS = frozenset({
    "GROUND_TRUTH", "MISSION_GOAL", "QUADRUPED_PLAN", "QUADRUPED_OBSERVER",
    "QUADROTOR_OBSERVER", "FAULT_EVENT", "QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY",
    "QUADROTOR_STATE",
})
"""Channels decoded in full (plus every ``STATUS_*``)."""

EXCHANGE_CHANNELS = ("QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY")
NO_SEQ_CHANNELS = frozenset({"PARAM_REQUEST", "PARAM_RESPONSE"})
"""Channels whose ``seq`` is a request id, not a per-publisher counter (not gap-counted)."""
SIM_TIME_CHANNELS = frozenset({"SIM_CLOCK", "GROUND_TRUTH"})
"""Channels stamped by the sim plant; their largest utime is the run's sim time."""
CLOCK_CHANNEL = "SIM_CLOCK"
"""The sim plant's tick, whose (utime, recorder stamp) pairs are kept in :attr:`LogData.clock`."""

BODIES = ("quadruped", "quadruped_com", "quadrotor", "payload")
CABLES = ("quadruped", "quadrotor")

_HEADER = struct.Struct(">qq")
_NAN3 = [math.nan] * 3


@dataclass
class LogData:
    """Everything :func:`cabletow.summary.summarize` and the report need, as arrays (time in
    seconds)."""

    path: str
    metadata: dict[str, dict[str, str]]
    run: dict[str, Any]
    scenario: dict[str, Any] | None
    scenario_name: str | None
    duration_s: float | None
    messages: int = 0
    undecodable: int = 0
    undecodable_by_channel: dict[str, int] = field(default_factory=dict)
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    sim_utime_max: int | None = None
    any_utime_max: int | None = None
    dropped_by_channel: dict[str, int] = field(default_factory=dict)
    count_by_channel: dict[str, int] = field(default_factory=dict)
    gt: dict[str, np.ndarray] = field(default_factory=dict)
    goals: dict[str, np.ndarray] = field(default_factory=dict)
    plans: dict[str, np.ndarray] = field(default_factory=dict)
    qp_obs: dict[str, np.ndarray] = field(default_factory=dict)
    """QUADRUPED_OBSERVER: t, force (force_world, world [N]), tau_1 (body [rad/s^2]), enabled, valid."""
    qr_obs: dict[str, np.ndarray] = field(default_factory=dict)
    qr_state: dict[str, np.ndarray] = field(default_factory=dict)
    """QUADROTOR_STATE (px4_link's report of the autopilot's estimate): t, p, quat, seq and
    command_utime (the stamp of the command held since the previous sample, 0 = none)."""
    px4_link: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    """(t, values) of every STATUS_PX4_LINK report (hover_throttle, calibrating, ...)."""
    status: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    link_values: dict[str, dict[int, dict[str, float]]] = field(default_factory=dict)
    """Robot link process -> pid -> the values of its last STATUS report."""
    fault_events: list[dict[str, Any]] = field(default_factory=list)
    exchange: dict[str, dict[str, list]] = field(default_factory=dict)
    clock: dict[str, np.ndarray] = field(default_factory=dict)
    """SIM_CLOCK, every tick in sim-time order: utime [us] and log_ns (the recorder's wall clock
    [ns]), both int64."""
    quadrotor_mass_kg: float = 1.8
    quadrotor_mass_source: str = ""
    obstacles: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False


def collect(log_path: str | os.PathLike) -> LogData:
    """One pass over ``log_path``: the arrays and counters the summary and plots use."""
    path = str(log_path)
    scan = Scan(path, validate_crc=False)  # a garbled chunk's payloads count as undecodable
    tally, samples = _Tally(), _Samples()
    for _schema, ch, msg in scan:
        data = msg.data if isinstance(msg.data, bytes) else bytes(msg.data)
        seen = tally.see(ch.topic, msg.publish_time, data)  # wall clock (log_time is sim time)
        if seen is None:
            continue
        if seen[0] is not None:
            samples.add(ch.topic, seen[1], msg.publish_time, seen[0])
        elif ch.topic == CLOCK_CHANNEL:  # not decoded: its header's utime is enough
            samples.clock.append((seen[1], msg.publish_time))
    meta = {m.name: dict(m.metadata) for m in scan.metadata}  # a repeated name keeps the last
    if tally.messages == 0 and scan.report.damaged and not meta:
        raise ValueError(f"not a readable MCAP file ({'; '.join(scan.report.errors)})")
    d = _configuration(path, meta)
    d.truncated = scan.report.damaged
    tally.fill(d)
    samples.fill(d)
    return d


def _configuration(path: str, meta: dict[str, dict[str, str]]) -> LogData:
    """The run's record, scenario, duration, quadrotor mass and obstacles from the metadata."""
    run = run_record(meta)
    sc = scenario_from_metadata(meta.get(SCENARIO_METADATA))
    name = run["scenario"] or (sc.get("name") if isinstance(sc, dict) else None)
    if sc is None:
        sc = scenario_defaults(name)
    duration = run["duration_s"]
    if duration is None and isinstance(sc, dict):
        duration = finite(sc.get("duration_s"))
    d = LogData(path=path, metadata=meta, run=run, scenario=sc, scenario_name=name, duration_s=duration)
    d.quadrotor_mass_kg, d.quadrotor_mass_source = quadrotor_mass(meta.get(PARAMS_METADATA))
    d.obstacles = obstacles_from_scenario(sc)
    return d


# ------------------------------------------------------------------------------- counting
def _fixed_size(cls: type) -> int | None:
    """Encoded size of ``cls`` if it has no strings or variable-length arrays, else None."""
    def fixed(c: type) -> bool:
        for tname, dims in zip(c.__typenames__, c.__dimensions__):
            if tname == "string":
                return False
            if dims is not None and any(not isinstance(d, int) for d in dims):
                return False
            if tname.startswith("cabletow.msgs."):
                from cabletow import msgs
                if not fixed(getattr(msgs, tname.rsplit(".", 1)[1])):
                    return False
        return True
    try:
        return len(cls().encode()) if fixed(cls) else None
    except Exception:  # noqa: BLE001
        return None


class _Channel:
    """One channel's type, how its payloads are checked, and its message counts."""

    __slots__ = ("name", "cls", "fp", "size", "decode", "count", "bad", "seq_keyed")

    def __init__(self, name: str):
        self.name = name
        try:
            self.cls: type | None = channels.type_of(name)
        except KeyError:
            self.cls = None
        self.fp = self.cls._get_packed_fingerprint() if self.cls is not None else None
        self.decode = self.cls is not None and (name in DECODED_CHANNELS
                                                or name.startswith(channels.STATUS_PREFIX))
        self.size = _fixed_size(self.cls) if (self.cls is not None and not self.decode) else None
        self.count = 0
        self.bad = 0
        self.seq_keyed = name not in NO_SEQ_CHANNELS

    def read(self, data: bytes) -> tuple[Any, int, int] | None:
        """(decoded message or None, utime, seq) of a sound payload; None for a bad one."""
        if self.decode:
            try:
                msg = wire.decode(data, self.cls)
            except wire.DecodeError:
                return None
            return msg, msg.utime, msg.seq
        ok = len(data) >= 24 and data[:8] == self.fp
        if ok and self.size is not None:
            ok = len(data) == self.size
        elif ok:
            try:
                wire.decode(data, self.cls)
            except wire.DecodeError:
                ok = False
        if not ok:
            return None
        utime, seq = _HEADER.unpack_from(data, 8)
        return None, utime, seq


class _SeqTrack:
    """Forward seq gaps of one publisher stream; undecodable messages in between are not loss."""

    __slots__ = ("last", "bad_since", "dropped")

    def __init__(self) -> None:
        self.last: int | None = None
        self.bad_since = 0
        self.dropped = 0

    def see(self, seq: int) -> None:
        if self.last is not None and seq > self.last + 1:
            self.dropped += max(seq - self.last - 1 - self.bad_since, 0)
        self.last = seq
        self.bad_since = 0


class _Tally:
    """Counts of every message: per channel, undecodable, lost (seq gaps), the largest utimes
    and the span of the recorder's clock."""

    def __init__(self) -> None:
        self.chans: dict[str, _Channel] = {}
        self.seqs: dict[str, _SeqTrack] = defaultdict(_SeqTrack)
        self.messages = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.sim_max: int | None = None
        self.any_max: int | None = None

    def see(self, ch: str, log_ns: int, data: bytes) -> tuple[Any, int] | None:
        """Count one message; (decoded message or None, utime) if its payload is sound."""
        self.messages += 1
        if self.first_ns is None:
            self.first_ns = log_ns
        self.last_ns = log_ns
        c = self.chans.get(ch)
        if c is None:
            c = self.chans[ch] = _Channel(ch)
        c.count += 1
        read = c.read(data) if c.cls is not None else None
        if read is None:
            c.bad += 1
            if c.cls is not None:
                self.seqs[ch].bad_since += 1
            return None
        msg, utime, seq = read
        if self.any_max is None or utime > self.any_max:
            self.any_max = utime
        if ch in SIM_TIME_CHANNELS and (self.sim_max is None or utime > self.sim_max):
            self.sim_max = utime
        # FAULT_EVENT is shared: the launcher numbers its own events but names the process
        # that recovered in them, so its sequence numbers say nothing about loss.
        if c.seq_keyed and ch != "FAULT_EVENT":
            self.seqs[ch].see(seq)
        return msg, utime

    def fill(self, d: LogData) -> None:
        d.messages = self.messages
        d.first_log_ns, d.last_log_ns = self.first_ns, self.last_ns
        d.sim_utime_max, d.any_utime_max = self.sim_max, self.any_max
        d.count_by_channel = {k: c.count for k, c in self.chans.items()}
        d.undecodable_by_channel = {k: c.bad for k, c in self.chans.items() if c.bad}
        d.undecodable = sum(d.undecodable_by_channel.values())
        dropped: dict[str, int] = defaultdict(int)
        for ch, tr in self.seqs.items():
            dropped[ch] += tr.dropped
        d.dropped_by_channel = dict(dropped)


# ------------------------------------------------------------------------------- samples
class _Samples:
    """The decoded channels' samples, one row per message, made arrays by :meth:`fill`."""

    def __init__(self) -> None:
        self.gt: list[tuple] = []
        self.goals: list[tuple] = []
        self.plans: list[tuple] = []
        self.qp_obs: list[tuple] = []
        self.qr_obs: list[tuple] = []
        self.qr_state: list[tuple] = []
        self.px4_link: list[tuple[float, dict[str, float]]] = []
        self.status: dict[str, list[dict[str, Any]]] = defaultdict(list)
        self.link_values: dict[str, dict[int, dict[str, float]]] = defaultdict(dict)
        self.faults: list[dict[str, Any]] = []
        self.exchange: dict[str, dict[str, list]] = {c: {"utime": [], "log_ns": []} for c in EXCHANGE_CHANNELS}
        self.clock: list[tuple[int, int]] = []

    def add(self, ch: str, utime: int, log_ns: int, msg: Any) -> None:
        t = utime * 1e-6
        if ch == "GROUND_TRUTH":
            self.gt.append(_truth_row(t, msg))
        elif ch == "MISSION_GOAL":
            self.goals.append((t, list(msg.payload_goal), msg.speed, list(msg.formation_offset),
                               msg.quadrotor_height, int(msg.phase)))
        elif ch == "QUADRUPED_PLAN":
            x0 = list(msg.x[0][3:6]) if msg.n > 0 and len(msg.x) > 0 else _NAN3
            t0 = msg.t0_utime if msg.t0_utime else msg.utime
            self.plans.append((t0 * 1e-6, list(msg.p_ref), x0, int(msg.source)))
        elif ch == "QUADRUPED_OBSERVER":
            self.qp_obs.append((t, list(msg.force_world), list(msg.tau_1), bool(msg.enabled), bool(msg.valid)))
        elif ch == "QUADROTOR_OBSERVER":
            self.qr_obs.append((t, list(msg.tau_2), bool(msg.enabled), bool(msg.valid)))
        elif ch == "QUADROTOR_STATE":
            self.qr_state.append((t, list(msg.p), list(msg.quat), msg.seq, msg.command_utime))
        elif ch == "FAULT_EVENT":
            self.faults.append({"t": t, "spec": msg.spec, "kind": msg.kind, "process": msg.process,
                                "detail": msg.detail})
        elif ch in self.exchange:
            self.exchange[ch]["utime"].append(utime)
            self.exchange[ch]["log_ns"].append(log_ns)
        else:  # STATUS_*
            self._status(ch, t, msg)

    def _status(self, ch: str, t: float, msg: Any) -> None:
        if msg.process in (*nodes.LINK_PROCESSES.values(), *nodes.INTERFACE_PROCESSES.values()):
            # (cabletow.robot_link.summary, cabletow.unitree.summary)
            self.link_values[msg.process][int(msg.pid)] = dict(zip(msg.keys, msg.values))
        if msg.process == "px4_link":  # (cabletow.summary.px4)
            self.px4_link.append((t, dict(zip(msg.keys, msg.values))))
        self.status[ch].append({
            "t": t, "process": msg.process, "pid": int(msg.pid), "state": int(msg.state),
            "steps": int(msg.steps), "p50": msg.step_p50_ms, "p99": msg.step_p99_ms,
            "max": msg.step_max_ms, "deadline_misses": int(msg.deadline_misses),
            "decode_errors": int(msg.decode_errors), "nonfinite": int(msg.nonfinite),
            "seq_gaps": int(msg.seq_gaps), "fallbacks": int(msg.fallbacks),
            "stale": int(msg.stale), "exceptions": int(msg.exceptions),
            "lockstep_timeouts": int(msg.lockstep_timeouts),
            "cpu": {k: v for k, v in zip(msg.keys, msg.values) if k.startswith("cpu_") and k != "cpu_s"},
        })

    def fill(self, d: LogData) -> None:
        d.gt = _truth_arrays(self.gt)
        d.goals = _arrays(self.goals, ("t", "goal", "speed", "offset", "height", "phase"))
        d.plans = _arrays(self.plans, ("t", "p_ref", "x0_p", "source"))
        d.qp_obs = _arrays(self.qp_obs, ("t", "force", "tau_1", "enabled", "valid"))
        d.qr_obs = _arrays(self.qr_obs, ("t", "tau_2", "enabled", "valid"))
        d.qr_state = by_time(_arrays(self.qr_state, ("t", "p", "quat", "seq", "command_utime")))
        d.px4_link = sorted(self.px4_link, key=lambda r: r[0])
        d.status = dict(self.status)
        d.link_values = dict(self.link_values)
        d.fault_events = self.faults
        d.exchange = self.exchange
        if self.clock:
            ticks = np.asarray(self.clock, dtype=np.int64)
            ticks = ticks[np.argsort(ticks[:, 0], kind="stable")]
            d.clock = {"utime": ticks[:, 0], "log_ns": ticks[:, 1]}


def _truth_row(t: float, msg: Any) -> tuple:
    """One GROUND_TRUTH sample in the column order of :func:`_truth_arrays`."""
    bodies = {b.name: b for b in msg.bodies}
    cables = {cb.robot: cb for cb in msg.cables}
    row: list[Any] = [t]
    for bname in BODIES:
        b = bodies.get(bname)
        row.append(list(b.p) if b is not None else _NAN3)
        row.append(list(b.quat) if b is not None else [math.nan] * 4)
    for cname in CABLES:
        cb = cables.get(cname)
        if cb is None:
            row.extend([math.nan, False, _NAN3, math.nan])
        else:
            row.extend([cb.tension, bool(cb.taut), list(cb.force_on_robot), cb.length - cb.rest_length])
    row.extend([list(msg.push_force), list(msg.wind_force), msg.payload_mass,
                bool(msg.quadruped_fell), bool(msg.quadrotor_crashed)])
    return tuple(row)


def _arrays(rows: list[tuple], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not rows:
        return {}
    cols = list(zip(*rows))
    return {k: np.asarray(v, dtype=float) for k, v in zip(names, cols)}


def _truth_arrays(rows: list[tuple]) -> dict[str, np.ndarray]:
    names = ["t"]
    for b in BODIES:
        names += [f"{b}.p", f"{b}.quat"]
    for c in CABLES:
        names += [f"cable.{c}.tension", f"cable.{c}.taut", f"cable.{c}.force", f"cable.{c}.stretch"]
    names += ["push_force", "wind_force", "payload_mass", "quadruped_fell", "quadrotor_crashed"]
    return by_time(_arrays(rows, tuple(names)))
