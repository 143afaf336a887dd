"""The run summary (CONTRACTS.md "Summary JSON") computed from a recorded MCAP log alone.

:func:`summarize` reads the log once (:func:`collect`), decoding only the channels it needs
(ground truth, mission goal, plans, observers, status, fault events, the two predicted
trajectories); every other payload is checked cheaply (fingerprint, fixed encoded size) and its
``utime``/``seq`` header read without decoding. :func:`format_table` renders the result.

Conventions
-----------
* Times are sim time [s] (message ``utime``) unless called wall time (MCAP ``publish_time``,
  the recorder's receive clock; ``log_time`` is the sim clock in a simulated run).
* Time matching is "nearest utime" within :data:`MATCH_TOLERANCE_S`; unmatched samples are left
  out.
* Towing phase: from the first QUADRUPED_PLAN whose ``p_ref`` moved (> :data:`TOW_MOTION_M`
  from the previous plan's) to the last such plan; if ``p_ref`` never moves, from the first
  plan to the end of the run; with no plans at all, the whole run (``towing.source`` says
  which).
* Every figure that cannot be computed is ``None``; the output is JSON-serialisable (no NaN).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib
import json
import math
import os
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from cabletow import channels, nodes
from cabletow import verdict as V
from cabletow.observers import figures as observer_figures
from cabletow.robot_link.summary import link_summary
from cabletow.unitree.summary import unitree_summary
from cabletow.runtime import wire
from cabletow.runtime.runner import CPU_PHASES

PARAMS_METADATA = "cabletow.params"
RUN_METADATA = "cabletow.run"
SCENARIO_METADATA = "cabletow.scenario"

MATCH_TOLERANCE_S = 0.02
"""Largest time difference accepted when pairing samples of two channels [s]."""
TOW_MOTION_M = 1e-3
"""A plan's p_ref must move more than this from the previous plan's to count as towing [m]."""
COMPLETED_FRACTION = 0.99
"""A run is complete when its sim time reached this fraction of duration_s [-]."""

DECODED_CHANNELS = frozenset({
    "GROUND_TRUTH", "MISSION_GOAL", "QUADRUPED_PLAN", "QUADRUPED_OBSERVER",
    "QUADROTOR_OBSERVER", "FAULT_EVENT", "QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY",
})
"""Channels decoded in full (plus every ``STATUS_*``)."""

EXCHANGE_CHANNELS = ("QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY")
NO_SEQ_CHANNELS = frozenset({"PARAM_REQUEST", "PARAM_RESPONSE"})
"""Channels whose ``seq`` is a request id, not a per-publisher counter (not gap-counted)."""
SIM_TIME_CHANNELS = frozenset({"SIM_CLOCK", "GROUND_TRUTH"})
"""Channels stamped by the sim plant; their largest utime is the run's sim time."""

_HEADER = struct.Struct(">qq")


# ------------------------------------------------------------------------------- small helpers
def _f(x: Any) -> float | None:
    """A finite Python float, or None."""
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _rms(values: np.ndarray) -> float | None:
    """RMS of the finite entries of a 1-D array (None if there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else None


def _norm_rows(a: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a, axis=1) if a.size else np.zeros(0)


def _clean(obj: Any) -> Any:
    """Recursively turn numpy scalars into Python ones and non-finite floats into None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _f(obj)
    return obj


def _parse_bool(text: Any, default: bool | None = None) -> bool | None:
    if isinstance(text, bool):
        return text
    if text is None:
        return default
    t = str(text).strip().lower()
    if t in ("true", "1", "yes", "on"):
        return True
    if t in ("false", "0", "no", "off", ""):
        return False
    return default


def _json_or_text(text: str) -> Any:
    """JSON value of ``text``; else a Python literal (a dict or list stringified with ``str``
    by the writer); else the text itself."""
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        pass
    if isinstance(text, str) and text[:1] in "[{(":
        try:
            return ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            pass
    return text


def _unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            nxt = node.get(p)
            if not isinstance(nxt, dict):
                nxt = {}
                node[p] = nxt
            node = nxt
        node[parts[-1]] = value
    return out


def scenario_from_metadata(record: dict[str, str] | None) -> dict[str, Any] | None:
    """The scenario dict (``scenarios.to_dict`` form) from a ``cabletow.scenario`` record.

    Accepts the encodings a string-valued MCAP metadata record can carry: one key holding the
    whole JSON object, one key per top-level field with JSON values, or flattened dotted keys.
    """
    if not record:
        return None
    if len(record) == 1:
        only = _json_or_text(next(iter(record.values())))
        if isinstance(only, dict):
            return only
    values = {k: _json_or_text(v) for k, v in record.items()}
    return _unflatten(values) if any("." in k for k in values) else values


def _scenario_defaults(name: str | None) -> dict[str, Any] | None:
    if not name:
        return None
    try:
        from cabletow.sim import scenarios as S
        return S.to_dict(S.scenario(name))
    except Exception:  # noqa: BLE001 - unknown name, or the sim stack missing
        return None


def obstacles_from_scenario(sc: dict[str, Any] | None) -> list[dict[str, Any]]:
    """True obstacles as boxes standing on the floor: {"center": [x, y], "size": [sx, sy, sz]}.

    Reads the scenario's ``obstacle`` (the wall: enabled, x, y, size) and, if present, a list
    ``obstacles`` of dicts with x, y (or center) and size.
    """
    out: list[dict[str, Any]] = []
    if not isinstance(sc, dict):
        return out

    def add(o: dict[str, Any]) -> None:
        try:
            if "center" in o:
                cx, cy = float(o["center"][0]), float(o["center"][1])
            else:
                cx, cy = float(o["x"]), float(o["y"])
            size = [float(s) for s in o.get("size", (0.2, 1.0, 2.0))]
            if len(size) == 2:
                size.append(math.inf)
            out.append({"center": [cx, cy], "size": size[:3]})
        except (KeyError, TypeError, ValueError, IndexError):
            pass

    ob = sc.get("obstacle")
    if isinstance(ob, dict) and _parse_bool(ob.get("enabled"), False):
        add(ob)
    for o in sc.get("obstacles") or []:
        if isinstance(o, dict) and _parse_bool(o.get("enabled", True), True):
            add(o)
    return out


def box_clearance_xy(xy: np.ndarray, center: Any, size: Any) -> np.ndarray:
    """Signed x-y distance from points (N, 2) to a box footprint: > 0 outside, < 0 inside [m]."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    half = 0.5 * np.asarray(size[:2], dtype=float)
    q = np.abs(xy - np.asarray(center[:2], dtype=float)) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def segments_hit_box(a: np.ndarray, b: np.ndarray, center: Any, size: Any) -> np.ndarray:
    """Whether each segment a[i]-b[i] (N, 3) passes through a box standing on the floor
    (footprint centre x-y, full size x, y, z) [bool (N,)]: the slab test."""
    a, b = np.asarray(a, float).reshape(-1, 3), np.asarray(b, float).reshape(-1, 3)
    lo = np.array([center[0] - 0.5 * size[0], center[1] - 0.5 * size[1], 0.0])
    hi = np.array([center[0] + 0.5 * size[0], center[1] + 0.5 * size[1], size[2]])
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - a) / d, (hi - a) / d
    parallel = np.abs(d) < 1e-12
    inside_slab = (a >= lo) & (a <= hi)
    t_near = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_far = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    enter, leave = t_near.max(axis=1), t_far.min(axis=1)
    return (enter <= leave) & (leave >= 0.0) & (enter <= 1.0)


def _episodes(flags: np.ndarray) -> int:
    """Number of runs of True in a boolean series."""
    f = np.asarray(flags, dtype=bool)
    return int(f[0]) + int(np.sum(f[1:] & ~f[:-1])) if f.size else 0


def _find_mass(obj: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], float]]:
    found = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == "mass_kg" and _f(v) is not None:
                found.append((path + (k,), float(v)))
            else:
                found.extend(_find_mass(v, path + (str(k),)))
    return found


def quadrotor_mass(params: dict[str, str] | None) -> tuple[float, str]:
    """The quadrotor's mass [kg] and where it came from: the sim plant's params (the true
    mass), else a quadrotor node's model, else :class:`QuadrotorModel`'s default."""
    parsed = {k: _json_or_text(v) for k, v in (params or {}).items()}
    for node in ("sim_plant", "sim"):
        for path, m in _find_mass(parsed.get(node)):
            if "quadrotor" in path:
                return m, f"{PARAMS_METADATA}:{node}." + ".".join(path)
    for node in sorted(parsed):
        if node.startswith("quadrotor") or node.startswith("px4"):
            for path, m in _find_mass(parsed[node]):
                return m, f"{PARAMS_METADATA}:{node}." + ".".join(path)
    from cabletow.models.quadrotor import QuadrotorModel
    return QuadrotorModel().mass_kg, "default:QuadrotorModel.mass_kg"


# ------------------------------------------------------------------------------- collection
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


@dataclass
class LogData:
    """Everything :func:`summarize` and the report need, as arrays (time in seconds)."""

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
    qr_obs: dict[str, np.ndarray] = field(default_factory=dict)
    status: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    link_values: dict[str, dict[int, dict[str, float]]] = field(default_factory=dict)
    """Robot link process -> pid -> the values of its last STATUS report."""
    fault_events: list[dict[str, Any]] = field(default_factory=list)
    exchange: dict[str, dict[str, list]] = field(default_factory=dict)
    quadrotor_mass_kg: float = 1.8
    quadrotor_mass_source: str = ""
    obstacles: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False


_BODIES = ("quadruped", "quadruped_com", "quadrotor", "payload")
_CABLES = ("quadruped", "quadrotor")


def _run_record(meta: dict[str, dict[str, str]]) -> dict[str, Any]:
    rec = meta.get(RUN_METADATA, {})
    run: dict[str, Any] = {
        "scenario": rec.get("scenario") or None,
        "duration_s": _f(rec.get("duration_s")),
        "seed": None,
        "lockstep": _parse_bool(rec.get("lockstep"), None),
        "interrupted": _parse_bool(rec.get("interrupted"), False),
        "faults": [],
        "present": RUN_METADATA in meta,
    }
    try:
        run["seed"] = int(rec["seed"]) if rec.get("seed") not in (None, "") else None
    except ValueError:
        run["seed"] = None
    faults = _json_or_text(rec.get("faults", "[]"))
    if isinstance(faults, str):
        faults = [s for s in faults.split(",") if s.strip()]
    run["faults"] = [str(s) for s in faults] if isinstance(faults, list) else []
    return run


class _LogReader:
    """Messages of an MCAP file in file (= recording) order, read with the streaming reader.

    Faster than the indexed reader's log-time merge (the recorder writes in receive order
    anyway), needs no summary section (reads unfinished ``.part`` files up to the damage) and
    collects the metadata records wherever they are in the file (a repeated name keeps the
    last record, as :func:`cabletow.mcaplog.reader.read_metadata`).
    """

    def __init__(self, path: str):
        self.path = path
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = False
        self.error = ""

    def __iter__(self):
        topics: dict[int, str] = {}
        with open(self.path, "rb") as f:
            records = iter(StreamReader(f, skip_magic=False).records)
            while True:
                try:
                    r = next(records)
                except StopIteration:
                    return
                except Exception as exc:  # noqa: BLE001 - truncated/garbled tail: stop there
                    self.truncated = True
                    self.error = f"{type(exc).__name__}: {exc}"
                    return
                if isinstance(r, Message):
                    topic = topics.get(r.channel_id)
                    if topic is not None:
                        data = r.data if isinstance(r.data, bytes) else bytes(r.data)
                        yield topic, r.publish_time, data  # wall clock (log_time is sim time)
                elif isinstance(r, Channel):
                    topics[r.id] = r.topic
                elif isinstance(r, Metadata):
                    self.metadata[r.name] = dict(r.metadata)


def collect(log_path: str | os.PathLike) -> LogData:
    """One pass over ``log_path``: the arrays and counters the summary and plots use."""
    path = str(log_path)
    d = LogData(path=path, metadata={}, run={}, scenario=None, scenario_name=None,
                duration_s=None)
    reader = _LogReader(path)

    chans: dict[str, _Channel] = {}
    seqs: dict[Any, _SeqTrack] = defaultdict(_SeqTrack)
    nan3 = [math.nan] * 3
    gt_rows: list[tuple] = []
    goal_rows: list[tuple] = []
    plan_rows: list[tuple] = []
    qp_rows: list[tuple] = []
    qr_rows: list[tuple] = []
    status: dict[str, list[dict[str, Any]]] = defaultdict(list)
    link_values: dict[str, dict[int, dict[str, float]]] = defaultdict(dict)
    faults: list[dict[str, Any]] = []
    exchange: dict[str, dict[str, list]] = {c: {"utime": [], "log_ns": []} for c in EXCHANGE_CHANNELS}
    sim_max = any_max = None
    n = 0
    first_ns = last_ns = None
    decode = wire.decode
    DecodeError = wire.DecodeError
    unpack = _HEADER.unpack_from

    for ch, log_ns, data in reader:
        n += 1
        if first_ns is None:
            first_ns = log_ns
        last_ns = log_ns
        c = chans.get(ch)
        if c is None:
            c = chans[ch] = _Channel(ch)
        c.count += 1
        if c.cls is None:
            c.bad += 1
            continue
        msg = None
        if c.decode:
            try:
                msg = decode(data, c.cls)
            except DecodeError:
                c.bad += 1
                seqs[ch].bad_since += 1
                continue
            utime, seq = msg.utime, msg.seq
        else:
            ok = len(data) >= 24 and data[:8] == c.fp
            if ok and c.size is not None:
                ok = len(data) == c.size
            elif ok:
                try:
                    decode(data, c.cls)
                except DecodeError:
                    ok = False
            if not ok:
                c.bad += 1
                seqs[ch].bad_since += 1
                continue
            utime, seq = unpack(data, 8)
        if any_max is None or utime > any_max:
            any_max = utime
        if ch in SIM_TIME_CHANNELS and (sim_max is None or utime > sim_max):
            sim_max = utime
        # FAULT_EVENT is shared: the launcher numbers its own events but names the process
        # that recovered in them, so its sequence numbers say nothing about loss.
        if c.seq_keyed and ch != "FAULT_EVENT":
            seqs[ch].see(seq)
        if msg is None:
            continue
        t = utime * 1e-6
        if ch == "GROUND_TRUTH":
            bodies = {b.name: b for b in msg.bodies}
            cables = {cb.robot: cb for cb in msg.cables}
            row: list[Any] = [t]
            for bname in _BODIES:
                b = bodies.get(bname)
                row.append(list(b.p) if b is not None else nan3)
                row.append(list(b.quat) if b is not None else [math.nan] * 4)
            for cname in _CABLES:
                cb = cables.get(cname)
                if cb is None:
                    row.extend([math.nan, False, nan3, math.nan])
                else:
                    row.extend([cb.tension, bool(cb.taut), list(cb.force_on_robot), cb.length - cb.rest_length])
            row.extend([list(msg.push_force), list(msg.wind_force), msg.payload_mass,
                        bool(msg.quadruped_fell), bool(msg.quadrotor_crashed)])
            gt_rows.append(tuple(row))
        elif ch == "MISSION_GOAL":
            goal_rows.append((t, list(msg.payload_goal), msg.speed, list(msg.formation_offset),
                              msg.quadrotor_height, int(msg.phase)))
        elif ch == "QUADRUPED_PLAN":
            x0 = list(msg.x[0][3:6]) if msg.n > 0 and len(msg.x) > 0 else nan3
            t0 = msg.t0_utime if msg.t0_utime else msg.utime
            plan_rows.append((t0 * 1e-6, list(msg.p_ref), x0, int(msg.source)))
        elif ch == "QUADRUPED_OBSERVER":
            qp_rows.append((t, list(msg.force_world), bool(msg.enabled), bool(msg.valid)))
        elif ch == "QUADROTOR_OBSERVER":
            qr_rows.append((t, list(msg.tau_2), bool(msg.enabled), bool(msg.valid)))
        elif ch == "FAULT_EVENT":
            faults.append({"t": t, "spec": msg.spec, "kind": msg.kind, "process": msg.process,
                           "detail": msg.detail})
        elif ch in exchange:
            exchange[ch]["utime"].append(utime)
            exchange[ch]["log_ns"].append(log_ns)
        else:  # STATUS_*
            if msg.process in (*nodes.LINK_PROCESSES.values(), *nodes.INTERFACE_PROCESSES.values()):
                # (cabletow.robot_link.summary, cabletow.unitree.summary)
                link_values[msg.process][int(msg.pid)] = dict(zip(msg.keys, msg.values))
            status[ch].append({
                "t": t, "process": msg.process, "pid": int(msg.pid), "state": int(msg.state),
                "steps": int(msg.steps), "p50": msg.step_p50_ms, "p99": msg.step_p99_ms,
                "max": msg.step_max_ms, "deadline_misses": int(msg.deadline_misses),
                "decode_errors": int(msg.decode_errors), "nonfinite": int(msg.nonfinite),
                "seq_gaps": int(msg.seq_gaps), "fallbacks": int(msg.fallbacks),
                "stale": int(msg.stale), "exceptions": int(msg.exceptions),
                "lockstep_timeouts": int(msg.lockstep_timeouts),
                "cpu": {k: v for k, v in zip(msg.keys, msg.values) if k.startswith("cpu_") and k != "cpu_s"},
            })

    meta = reader.metadata
    if n == 0 and reader.truncated and not meta:
        raise ValueError(f"not a readable MCAP file ({reader.error})")
    run = _run_record(meta)
    sc = scenario_from_metadata(meta.get(SCENARIO_METADATA))
    name = run["scenario"] or (sc.get("name") if isinstance(sc, dict) else None)
    if sc is None:
        sc = _scenario_defaults(name)
    duration = run["duration_s"]
    if duration is None and isinstance(sc, dict):
        duration = _f(sc.get("duration_s"))
    d.metadata, d.run, d.scenario, d.scenario_name, d.duration_s = meta, run, sc, name, duration
    d.quadrotor_mass_kg, d.quadrotor_mass_source = quadrotor_mass(meta.get(PARAMS_METADATA))
    d.obstacles = obstacles_from_scenario(sc)
    d.truncated = reader.truncated
    d.messages = n
    d.first_log_ns, d.last_log_ns = first_ns, last_ns
    d.sim_utime_max, d.any_utime_max = sim_max, any_max
    d.count_by_channel = {k: c.count for k, c in chans.items()}
    d.undecodable_by_channel = {k: c.bad for k, c in chans.items() if c.bad}
    d.undecodable = sum(d.undecodable_by_channel.values())
    dropped: dict[str, int] = defaultdict(int)
    for key, tr in seqs.items():
        ch = key[0] if isinstance(key, tuple) else key
        if chans.get(ch) is not None and chans[ch].cls is not None:
            dropped[ch] += tr.dropped
    d.dropped_by_channel = dict(dropped)
    d.gt = _gt_arrays(gt_rows)
    d.goals = _arrays(goal_rows, ("t", "goal", "speed", "offset", "height", "phase"))
    d.plans = _arrays(plan_rows, ("t", "p_ref", "x0_p", "source"))
    d.qp_obs = _arrays(qp_rows, ("t", "force", "enabled", "valid"))
    d.qr_obs = _arrays(qr_rows, ("t", "tau_2", "enabled", "valid"))
    d.status = dict(status)
    d.link_values = dict(link_values)
    d.fault_events = faults
    d.exchange = exchange
    return d


def _arrays(rows: list[tuple], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not rows:
        return {}
    cols = list(zip(*rows))
    return {k: np.asarray(v, dtype=float) for k, v in zip(names, cols)}


def _gt_arrays(rows: list[tuple]) -> dict[str, np.ndarray]:
    names = ["t"]
    for b in _BODIES:
        names += [f"{b}.p", f"{b}.quat"]
    for c in _CABLES:
        names += [f"cable.{c}.tension", f"cable.{c}.taut", f"cable.{c}.force", f"cable.{c}.stretch"]
    names += ["push_force", "wind_force", "payload_mass", "quadruped_fell", "quadrotor_crashed"]
    out = _arrays(rows, tuple(names))
    if out:
        order = np.argsort(out["t"], kind="stable")
        out = {k: v[order] for k, v in out.items()}
    return out


# ------------------------------------------------------------------------------- computation
def nearest(t_ref: np.ndarray, t_query: np.ndarray,
            tol: float = MATCH_TOLERANCE_S) -> tuple[np.ndarray, np.ndarray]:
    """For each query time, the index of the nearest ``t_ref`` (sorted) and whether it lies
    within ``tol``."""
    t_ref = np.asarray(t_ref, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    if t_ref.size == 0 or t_query.size == 0:
        return np.zeros(t_query.size, dtype=int), np.zeros(t_query.size, dtype=bool)
    i = np.searchsorted(t_ref, t_query)
    lo = np.clip(i - 1, 0, t_ref.size - 1)
    hi = np.clip(i, 0, t_ref.size - 1)
    pick = np.where(np.abs(t_ref[hi] - t_query) < np.abs(t_query - t_ref[lo]), hi, lo)
    ok = np.abs(t_ref[pick] - t_query) <= tol + 1e-9
    return pick, ok


def _sorted(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if not a:
        return a
    order = np.argsort(a["t"], kind="stable")
    return {k: v[order] for k, v in a.items()}


def towing_phase(d: LogData) -> tuple[float | None, float | None, str]:
    """(start [s], end [s], source) of the towing phase (see the module doc)."""
    pl = d.plans
    if pl:
        t, p = pl["t"], pl["p_ref"]
        moved = np.nonzero(np.linalg.norm(np.diff(p, axis=0), axis=1) > TOW_MOTION_M)[0] + 1 \
            if len(t) > 1 else np.zeros(0, dtype=int)
        if moved.size:
            return float(t[moved[0]]), float(t[moved[-1]]), "plan_motion"
        end = d.sim_utime_max * 1e-6 if d.sim_utime_max is not None else float(np.max(t))
        return float(t[0]), max(float(end), float(t[0])), "first_plan"
    if d.gt:
        return float(d.gt["t"][0]), float(d.gt["t"][-1]), "whole_run"
    return None, None, "none"


def offset_at(d: LogData, t: np.ndarray) -> np.ndarray | None:
    """p^d (formation offset) in force at each time: latest MISSION_GOAL at or before t (the
    first goal before any), else the scenario's formation.offset; None if neither."""
    t = np.asarray(t, dtype=float)
    g = _sorted(d.goals)
    if g:
        idx = np.clip(np.searchsorted(g["t"], t, side="right") - 1, 0, len(g["t"]) - 1)
        return g["offset"][idx]
    off = None
    if isinstance(d.scenario, dict):
        off = (d.scenario.get("formation") or {}).get("offset")
    try:
        arr = np.asarray(off, dtype=float).reshape(3)
    except (TypeError, ValueError):
        return None
    return np.tile(arr, (t.size, 1))


def phase_at(d: LogData, t: np.ndarray) -> np.ndarray | None:
    g = _sorted(d.goals)
    if not g:
        return None
    idx = np.clip(np.searchsorted(g["t"], t, side="right") - 1, 0, len(g["t"]) - 1)
    return g["phase"][idx]


def tilt_deg(quat: np.ndarray) -> np.ndarray:
    """Angle between body z and world z of (N, 4) quaternions (w, x, y, z) [deg]."""
    q = np.asarray(quat, dtype=float).reshape(-1, 4)
    nrm = np.sum(q * q, axis=1)
    r22 = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2) / np.where(nrm > 0, nrm, np.nan)
    return np.degrees(np.arccos(np.clip(r22, -1.0, 1.0)))


def roll_pitch_deg(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-Y-X Euler roll and pitch of (N, 4) quaternions (w, x, y, z) [deg]."""
    q = np.asarray(quat, dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return np.degrees(roll), np.degrees(pitch)


def _in_window(t: np.ndarray, start: float | None, end: float | None) -> np.ndarray:
    if start is None or end is None:
        return np.zeros(np.asarray(t).size, dtype=bool)
    return (t >= start - 1e-9) & (t <= end + 1e-9)


def _observer_errors(d: LogData, obs: dict[str, np.ndarray], key: str, truth: np.ndarray,
                     mask: np.ndarray) -> tuple[float | None, float | None, int]:
    """RMS |estimate - truth| and RMS |truth| over the GT samples in ``mask`` that have an
    observer sample within the tolerance."""
    if not obs or not d.gt or not mask.any():
        return None, None, 0
    o = _sorted(obs)
    t = d.gt["t"][mask]
    idx, ok = nearest(o["t"], t)
    if not ok.any():
        return None, None, 0
    tr = truth[mask][ok]
    est = o[key][idx[ok]]
    good = np.all(np.isfinite(tr), axis=1) & np.all(np.isfinite(est), axis=1)
    if not good.any():
        return None, None, 0
    return _rms(_norm_rows(est[good] - tr[good])), _rms(_norm_rows(tr[good])), int(good.sum())


def cable_figures(d: LogData, tow: np.ndarray) -> dict[str, Any]:
    """Each cable's largest stretch beyond its length over the run, the fraction of the tow it
    was taut, and the times a cable passed through an obstacle: the straight line between the
    robot's and the payload's body origins (within 0.15 m of the attachments) through a box."""
    gt, out = d.gt, {}
    for c in _CABLES:
        stretch = gt[f"cable.{c}.stretch"] if gt else np.zeros(0)
        finite = stretch[np.isfinite(stretch)]
        out[f"cable.{c}.max_stretch_m"] = float(max(0.0, finite.max())) if finite.size else None
        out[f"cable.{c}.taut_fraction"] = float(np.mean(gt[f"cable.{c}.taut"][tow])) if gt and tow.any() else None
    crossing = np.zeros(gt["t"].size if gt else 0, dtype=bool)
    for ob in d.obstacles if gt else []:
        for robot in ("quadruped", "quadrotor"):
            crossing |= segments_hit_box(gt[f"{robot}.p"], gt["payload.p"], ob["center"], ob["size"])
    out["cable.obstacle_crossings"] = _episodes(crossing) if gt else None
    out["cable.obstacle_crossing_s"] = float(crossing.sum() * np.median(np.diff(gt["t"]))) if crossing.any() else (0.0 if gt else None)
    return out


def observer_gains(d: LogData, node: str) -> tuple[float, float, float]:
    """(gamma_1, gamma_2, epsilon) of the velocity channel (6c)/(7c) of ``node`` as the run
    used them (the log's cabletow.params), else the node's defaults."""
    params = _json_or_text((d.metadata.get(PARAMS_METADATA) or {}).get(node, ""))
    if not isinstance(params, dict):
        entry = nodes.REGISTRY[node]
        params = dataclasses.asdict(getattr(importlib.import_module(entry.module), entry.params_class)())
    return float(params["gamma_1"]), float(params["gamma_2"]), float(params["epsilon"])


def _implementation_figures(d: LogData, obs: dict[str, np.ndarray], key: str, truth: np.ndarray | None,
                            mask: np.ndarray, node: str, start: float | None,
                            end: float | None) -> tuple[float | None, float | None]:
    """Implementation error and worst 2 s bias of an observer over the tow (see
    :mod:`cabletow.observers.figures`)."""
    if truth is None or not obs or not d.gt or not mask.any() or start is None or end is None:
        return None, None
    k1, k2, eps = observer_gains(d, node)
    t = d.gt["t"]
    ideal = observer_figures.ideal_estimate(t, truth, k1, k2, eps)
    o = _sorted(obs)
    idx, ok = nearest(o["t"], t)
    use = mask & ok
    if not use.any():
        return None, None
    est = o[key][idx[use]]
    return (observer_figures.implementation_error(est, ideal[use], truth[use]),
            observer_figures.worst_window_bias(t[use], est - truth[use], start, end))


def _rel(err: float | None, truth: float | None) -> float | None:
    if err is None or truth is None or truth <= 0.0:
        return None
    return err / truth


def _percentile(values: list[float], q: float) -> float | None:
    v = np.asarray([x for x in values if _f(x) is not None], dtype=float)
    return float(np.percentile(v, q)) if v.size else None


def _last_per_pid(rows: list[dict[str, Any]], field_names: tuple[str, ...]) -> int:
    last: dict[int, dict[str, Any]] = {}
    for r in rows:
        last[r["pid"]] = r
    return int(sum(sum(r[f] for f in field_names) for r in last.values()))


def fault_summary(d: LogData) -> list[dict[str, Any]]:
    """One entry per fault spec (from FAULT_EVENT; specs only named in the run record get
    injected_at_s None). Events with an empty spec go to the latest fault injected before them."""
    order: list[str] = []
    ev_by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    injected_times: list[tuple[float, str]] = []
    events = sorted(d.fault_events, key=lambda e: e["t"])
    for e in events:
        if e["spec"] and e["kind"] == "injected":
            injected_times.append((e["t"], e["spec"]))
    for e in events:
        spec = e["spec"]
        if not spec:
            prior = [s for (t, s) in injected_times if t <= e["t"] + 1e-9]
            if not prior:
                continue
            spec = prior[-1]
        if spec not in ev_by:
            order.append(spec)
        ev_by[spec].append(e)
    for spec in d.run.get("faults", []):
        if spec not in ev_by:
            order.append(spec)
            ev_by[spec] = []
    out = []
    for spec in order:
        evs = ev_by[spec]

        def first(kind: str) -> dict[str, Any] | None:
            return next((e for e in evs if e["kind"] == kind), None)

        inj, det, fb, rec = first("injected"), first("detected"), first("fallback"), first("recovered")
        out.append({
            "spec": spec,
            "injected_at_s": inj["t"] if inj else None,
            "detected_at_s": det["t"] if det else None,
            "fallback": fb["detail"] if fb else None,
            "fallback_at_s": fb["t"] if fb else None,
            "recovered_at_s": rec["t"] if rec else None,
            "process": inj["process"] if inj else (evs[0]["process"] if evs else None),
            "detected_by": det["process"] if det else None,
            "fallback_by": fb["process"] if fb else None,
            "recovered_by": rec["process"] if rec else None,
            "events": len(evs),
        })
    return out


def payload_goal_xy(d: LogData) -> np.ndarray | None:
    """The payload's goal, world x-y [m]: the last MISSION_GOAL's, else the scenario's."""
    if d.goals:
        return _sorted(d.goals)["goal"][-1][:2]
    if isinstance(d.scenario, dict) and isinstance(d.scenario.get("goal"), dict):
        gx, gy = _f(d.scenario["goal"].get("x")), _f(d.scenario["goal"].get("y"))
        if gx is not None and gy is not None:
            return np.array([gx, gy])
    return None


def compute(d: LogData) -> dict[str, Any]:
    """The summary dict from collected log data (see :func:`summarize`)."""
    s: dict[str, Any] = {}
    gt = d.gt
    s["scenario"] = d.scenario_name
    s["log"] = os.path.basename(d.path)
    s["log_truncated"] = d.truncated
    sim_time = d.sim_utime_max if d.sim_utime_max is not None else d.any_utime_max
    s["sim_time_s"] = sim_time * 1e-6 if sim_time is not None else None
    wall = (d.last_log_ns - d.first_log_ns) * 1e-9 if d.first_log_ns is not None else None
    s["wall_time_s"] = wall
    s["realtime_factor"] = (s["sim_time_s"] / wall) if (wall and s["sim_time_s"] is not None) else None
    s["duration_s"] = d.duration_s
    s["seed"] = d.run.get("seed")
    s["lockstep"] = d.run.get("lockstep")
    s["interrupted"] = bool(d.run.get("interrupted"))

    fell = bool(np.any(gt["quadruped_fell"] > 0.5)) if gt else None
    crashed = bool(np.any(gt["quadrotor_crashed"] > 0.5)) if gt else None
    if d.duration_s is None or s["sim_time_s"] is None:
        s["completed"] = None
    else:
        s["completed"] = bool(not s["interrupted"]
                              and s["sim_time_s"] >= COMPLETED_FRACTION * d.duration_s
                              and not fell and not crashed)

    # --- payload
    goal_xy = payload_goal_xy(d)
    s["payload.goal_x_m"] = goal_xy[0] if goal_xy is not None else None
    s["payload.goal_y_m"] = goal_xy[1] if goal_xy is not None else None
    s["payload.final_error_m"] = (float(np.linalg.norm(gt["payload.p"][-1][:2] - goal_xy))
                                  if gt and goal_xy is not None else None)

    # --- towing phase
    start, end, source = towing_phase(d)
    s["towing.start_s"], s["towing.end_s"], s["towing.source"] = start, end, source
    gmask = _in_window(gt["t"], start, end) if gt else np.zeros(0, dtype=bool)

    # --- quadruped
    s["quadruped.fell"] = fell
    # tilt from the first settling on: the drop onto the feet at start-up is not a gait's tilt
    settled = V.settled_at(gt["t"], gt["quadruped.p"][:, 2]) if gt else None
    s["quadruped.settled_at_s"] = settled
    s["quadruped.max_tilt_deg"] = (float(np.nanmax(tilt_deg(gt["quadruped.quat"][gt["t"] >= settled])))
                                   if gt and settled is not None else None)
    track = None
    n_track = 0
    if d.plans and gt:
        pl = d.plans
        pm = _in_window(pl["t"], start, end)
        idx, ok = nearest(gt["t"], pl["t"][pm])
        if ok.any():
            err = np.linalg.norm(gt["quadruped_com.p"][idx[ok], :2] - pl["p_ref"][pm][ok, :2], axis=1)
            track = _rms(err)
            n_track = int(np.isfinite(err).sum())
    s["quadruped.track_rms_m"] = track
    s["quadruped.track_samples"] = n_track

    # --- quadrotor
    s["quadrotor.crashed"] = crashed
    s["quadrotor.mass_kg"] = d.quadrotor_mass_kg
    s["quadrotor.mass_source"] = d.quadrotor_mass_source
    form = hover = None
    if gt:
        off = offset_at(d, gt["t"])
        if off is not None:
            ferr = np.linalg.norm(gt["quadruped_com.p"] - gt["quadrotor.p"] - off, axis=1)
            form = _rms(ferr[gmask]) if gmask.any() else None
            ph = phase_at(d, gt["t"])
            after = (gt["t"] > end + 1e-9) if end is not None else np.zeros_like(gmask)
            if ph is not None:
                after &= ph == 1
            hover = _rms(ferr[after]) if after.any() else None
    s["quadrotor.formation_rms_m"] = form
    s["quadrotor.hover_rms_m"] = hover

    # --- separation and obstacles
    s["min_separation_m"] = (float(np.nanmin(np.linalg.norm(gt["quadruped.p"] - gt["quadrotor.p"], axis=1)))
                             if gt and np.isfinite(gt["quadrotor.p"]).any()
                             and np.isfinite(gt["quadruped.p"]).any() else None)
    s["obstacles"] = len(d.obstacles)
    qp_clear = qr_clear = None
    if d.obstacles and gt:
        for ob in d.obstacles:
            cq = box_clearance_xy(gt["quadruped.p"][:, :2], ob["center"], ob["size"])
            cq = cq[np.isfinite(cq)]
            if cq.size:
                v = float(cq.min())
                qp_clear = v if qp_clear is None else min(qp_clear, v)
            below = gt["quadrotor.p"][:, 2] <= ob["size"][2]
            cr = box_clearance_xy(gt["quadrotor.p"][below, :2], ob["center"], ob["size"])
            cr = cr[np.isfinite(cr)]
            if cr.size:
                v = float(cr.min())
                qr_clear = v if qr_clear is None else min(qr_clear, v)
    both = [c for c in (qp_clear, qr_clear) if c is not None]
    s["min_obstacle_clearance_m"] = min(both) if both else None
    s["quadruped.min_obstacle_clearance_m"] = qp_clear
    s["quadrotor.min_obstacle_clearance_m"] = qr_clear
    s.update(cable_figures(d, gmask))

    # --- observers
    if gt:
        f_qp = gt["cable.quadruped.force"]
        f_qr = gt["cable.quadrotor.force"] / d.quadrotor_mass_kg
        e1, t1, n1 = _observer_errors(d, d.qp_obs, "force", f_qp, gmask)
        e2, t2, n2 = _observer_errors(d, d.qr_obs, "tau_2", f_qr, gmask)
        e3, t3, _ = _observer_errors(d, d.qp_obs, "force", f_qp + gt["push_force"], gmask)
        e4, t4, _ = _observer_errors(d, d.qr_obs, "tau_2",
                                     f_qr + gt["wind_force"] / d.quadrotor_mass_kg, gmask)
    else:
        e1 = t1 = e2 = t2 = e3 = t3 = e4 = t4 = None
        n1 = n2 = 0
    s["observer.quadruped_force_rms_error_n"] = e1
    s["observer.quadruped_force_rms_n"] = t1
    s["observer.quadruped_relative_error"] = _rel(e1, t1)
    s["observer.quadruped_samples"] = n1
    s["observer.quadrotor_rms_error"] = e2
    s["observer.quadrotor_rms_truth"] = t2
    s["observer.quadrotor_relative_error"] = _rel(e2, t2)
    s["observer.quadrotor_samples"] = n2
    s["observer.quadruped_total_force_rms_error_n"] = e3
    s["observer.quadrotor_total_rms_error"] = e4
    # against what each observer's own filter makes of the truth (cabletow.observers.figures)
    for robot, obs, key, node, bias_key in (("quadruped", d.qp_obs, "force", "quadruped_observer", "bias_n"),
                                            ("quadrotor", d.qr_obs, "tau_2", "quadrotor_observer", "bias")):
        total = (f_qp + gt["push_force"] if robot == "quadruped" else
                 f_qr + gt["wind_force"] / d.quadrotor_mass_kg) if gt else None
        imp, bias = _implementation_figures(d, obs, key, total, gmask, node, start, end)
        s[f"observer.{robot}_implementation_error"] = imp
        s[f"observer.{robot}_{bias_key}"] = bias

    # --- timing
    decode_errors = 0
    for ch in sorted(d.status):
        rows = d.status[ch]
        proc = next((r["process"] for r in reversed(rows) if r["process"]), "") \
            or ch[len(channels.STATUS_PREFIX):].lower()
        timed = [r for r in rows if r["max"] > 0.0]
        pre = f"timing.{proc}."
        s[pre + "p50_ms"] = _percentile([r["p50"] for r in timed], 50)
        s[pre + "p99_ms"] = _percentile([r["p99"] for r in timed], 99)
        s[pre + "max_ms"] = max((r["max"] for r in timed), default=None)
        s[pre + "deadline_misses"] = _last_per_pid(rows, ("deadline_misses",))
        s[pre + "restarts"] = max(len({r["pid"] for r in rows}) - 1, 0)
        s[pre + "fallbacks"] = _last_per_pid(rows, ("fallbacks",))
        s[pre + "seq_gaps"] = _last_per_pid(rows, ("seq_gaps",))
        s[pre + "lockstep_timeouts"] = _last_per_pid(rows, ("lockstep_timeouts",))
        s[pre + "exceptions"] = _last_per_pid(rows, ("exceptions",))
        s[pre + "reports"] = len(rows)
        for phase in CPU_FIELDS:  # mean over the reports after the first (which covers no step)
            per_report = [r["cpu"][phase] for r in rows[1:] if phase in r.get("cpu", {})]
            s[pre + phase] = float(np.mean(per_report)) if per_report else None
        decode_errors += _last_per_pid(rows, ("decode_errors", "nonfinite"))

    # --- messages
    s["messages.recorded"] = d.messages
    s["messages.dropped"] = int(sum(d.dropped_by_channel.values()))
    s["messages.decode_errors"] = decode_errors
    s["messages.undecodable_in_log"] = d.undecodable
    for ch in sorted(d.dropped_by_channel):
        if d.dropped_by_channel[ch]:
            s[f"messages.dropped_by_channel.{ch}"] = d.dropped_by_channel[ch]
    for ch in sorted(d.undecodable_by_channel):
        s[f"messages.undecodable_by_channel.{ch}"] = d.undecodable_by_channel[ch]

    # --- exchange between the robots
    for ch in EXCHANGE_CHANNELS:
        ut = np.asarray(d.exchange.get(ch, {}).get("utime", []), dtype=float) * 1e-6
        ln = np.asarray(d.exchange.get(ch, {}).get("log_ns", []), dtype=float) * 1e-9
        s[f"exchange.{ch}.count"] = int(ut.size)
        s[f"exchange.{ch}.max_gap_s"] = float(np.max(np.diff(ut))) if ut.size > 1 else None
        s[f"exchange.{ch}.max_wall_gap_s"] = float(np.max(np.diff(ln))) if ln.size > 1 else None

    s.update(link_summary(d.link_values))
    s.update(unitree_summary(d.link_values.get("unitree_link", {})))
    s["faults"] = fault_summary(d)
    _mission(s, d)
    return _clean(s)


def _mission(s: dict[str, Any], d: LogData) -> None:
    """``mission.phases`` and the verdict ``mission.succeeded`` (:mod:`cabletow.verdict`)."""
    gt = d.gt
    if not gt:
        s["mission.phases"], s["mission.succeeded"], s["mission.failures"] = {}, None, ["no ground truth"]
        return
    phases = V.mission_phases(gt["t"], gt["quadrotor.p"], s["towing.start_s"], s["towing.end_s"])
    s["mission.phases"] = {p.name: p.to_dict() for p in phases}
    landed = phases[-1].end_s is not None and V.stopped(gt["t"], gt["quadrotor.p"])
    ok, why = V.succeeded(completed=s["completed"], fell=s["quadruped.fell"], crashed=s["quadrotor.crashed"],
                          payload_error_m=s["payload.final_error_m"],
                          quadruped_stopped=V.stopped(gt["t"], gt["quadruped_com.p"]), landed=landed)
    s["mission.succeeded"], s["mission.failures"] = ok, why


CPU_FIELDS = tuple(f"cpu_{phase}_ms" for phase in (*CPU_PHASES, "other"))
"""CPU per step by phase, from each process's STATUS (:func:`cabletow.runtime.runner.LcmRunner._add_cpu_figures`)."""
TIMING_FIELDS = ("p50_ms", "p99_ms", "max_ms", "deadline_misses", "restarts", "fallbacks", "seq_gaps",
                 "lockstep_timeouts", "exceptions", "reports", *CPU_FIELDS)
"""The per-process keys ``timing.<process>.<field>`` of a summary."""

LAUNCHER_KEYS = ("launcher.completed", "launcher.exit_code", "launcher.reason", "launcher.wall_time_s",
                 "launcher.restarts", "launcher.split")
"""Keys ``cabletow sim`` adds to the summary it writes (not computable from the log alone)."""


@functools.cache
def known_keys() -> frozenset[str]:
    """Every scalar key a summary of a full run can hold (what a campaign criterion may name)."""
    empty = LogData(path="", metadata={}, run={}, scenario=None, scenario_name=None, duration_s=None)
    keys = set(compute(empty))
    keys |= {f"timing.{p}.{f}" for p in nodes.CONTROL_PROCESSES for f in TIMING_FIELDS}
    keys |= {f"timing.{p}.cpu_s" for p in (*nodes.CONTROL_PROCESSES, "sim_plant", "recorder")}
    keys |= {f"stack.cpu_cores.{c}" for c in ("quadruped", "quadrotor", "plant", "recorder")}
    return frozenset(keys | set(LAUNCHER_KEYS))


def summarize(log_path: str | os.PathLike) -> dict[str, Any]:
    """The CONTRACTS summary of the run recorded in ``log_path`` (flat dotted keys)."""
    return compute(collect(log_path))


# ------------------------------------------------------------------------------- table
def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != 0.0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.3e}"
        return f"{v:.4f}".rstrip("0").rstrip(".") if abs(v) < 100 else f"{v:.1f}"
    return str(v)


def format_table(summary: dict[str, Any]) -> str:
    """The summary as a fixed-width two-column table (timing as one row per process)."""
    lines: list[str] = []
    width = 44
    timing: dict[str, dict[str, Any]] = defaultdict(dict)
    for key, value in summary.items():
        if key == "faults":
            continue
        if key.startswith("timing."):
            proc, _, fld = key[len("timing."):].rpartition(".")
            timing[proc][fld] = value
            continue
        lines.append(f"{key:<{width}} {_fmt(value)}")
    if timing:
        lines.append("")
        cols = ("p50_ms", "p99_ms", "max_ms", "deadline_misses", "restarts", "fallbacks")
        lines.append(f"{'process':<24}" + "".join(f"{c:>16}" for c in cols))
        for proc in sorted(timing):
            lines.append(f"{proc:<24}" + "".join(f"{_fmt(timing[proc].get(c)):>16}" for c in cols))
    faults = summary.get("faults") or []
    lines.append("")
    if not faults:
        lines.append("faults: none")
    else:
        lines.append("faults:")
        hdr = ("spec", "injected_at_s", "detected_at_s", "recovered_at_s", "process", "fallback")
        lines.append("  " + f"{hdr[0]:<32}" + "".join(f"{h:>15}" for h in hdr[1:4])
                     + f"  {hdr[4]:<20} {hdr[5]}")
        for f in faults:
            lines.append("  " + f"{str(f.get('spec')):<32}"
                         + "".join(f"{_fmt(f.get(h)):>15}" for h in hdr[1:4])
                         + f"  {_fmt(f.get('process')):<20} {_fmt(f.get('fallback'))}")
    return "\n".join(lines)
