"""Transport-free driver of one node: validation, input selection, stepping, status.

The LCM runner, the in-process composer and log replay all feed a :class:`NodeDriver` with raw
``(channel, bytes)`` and ask it to step at tick times, so the three ways of running a node
select inputs by exactly the same rule:

* every payload is decoded strictly (:func:`cabletow.runtime.wire.decode`); rejects are
  counted by reason and dropped;
* at a step at time t the node sees, per input, the newest message with ``utime <= t``
  (``< t`` for ``lag`` inputs, ``<= t - delay_s`` for delayed ones); older than
  ``max_age_s`` it sees ``None`` and ``stale`` counts;
* an exception in ``step`` or a non-finite output is counted and replaced by the node's
  ``safe_output``; if that fails too, nothing is published for the step.
"""

from __future__ import annotations

import collections
import math
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np

from cabletow import channels, msgs
from cabletow.runtime import wire
from cabletow.runtime.node import Inbox, Input, Node, from_utime, to_utime

HISTORY_LEN = 256
"""Messages kept per input channel for selection by utime [-]."""
INT64_MAX = 2**63 - 1
"""Largest value an int64_t status counter can carry [-]."""


@dataclass
class Counters:
    received: int = 0
    decode_errors: int = 0
    nonfinite: int = 0
    stale: int = 0
    seq_gaps: int = 0
    exceptions: int = 0
    fallbacks: int = 0
    steps: int = 0
    deadline_misses: int = 0
    lockstep_timeouts: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)


def _selection_bound(spec: Input, utime: int) -> int:
    """Latest message stamp [us] the step at ``utime`` may use on ``spec``."""
    return utime - to_utime(spec.delay_s) - (1 if spec.lag else 0)


class NodeDriver:
    """Owns one node's inputs, counters and output sequence numbers."""

    def __init__(self, node: Node, log: Callable[[str], None] | None = None):
        self.node = node
        self.inputs: dict[str, Input] = {i.channel: i for i in node.inputs}
        self.history: dict[str, collections.deque] = {
            c: collections.deque(maxlen=HISTORY_LEN) for c in self.inputs
        }
        self.pending: dict[str, list] = {c: [] for c, i in self.inputs.items() if i.history}
        self.last_seq: dict[str, int] = {}
        self.out_seq: dict[str, int] = collections.defaultdict(int)
        self.counters = Counters()
        self.last_error = ""
        self._log = log or (lambda s: None)
        self._period_us = to_utime(node.period_s)
        self.cpu_s: collections.Counter = collections.Counter()
        """CPU time [s] spent in the node's steps (``step``, input selection included) and in
        encoding their outputs (``encode``); the runner adds its own phases and reads it out."""

    # -- input -----------------------------------------------------------------------------------
    def on_message(self, channel: str, data: bytes) -> Any | None:
        """Validate and store one payload; returns the decoded message or None if rejected."""
        spec = self.inputs.get(channel)
        if spec is None:
            return None
        self.counters.received += 1
        try:
            msg = wire.decode(data, channels.type_of(channel))
        except wire.DecodeError as exc:
            if exc.reason is wire.Reject.NONFINITE:
                self.counters.nonfinite += 1
            else:
                self.counters.decode_errors += 1
            self.counters.by_reason[exc.reason.value] = self.counters.by_reason.get(exc.reason.value, 0) + 1
            self.last_error = f"{channel}: {exc}"
            return None
        seq = int(getattr(msg, "seq", 0))
        prev = self.last_seq.get(channel)
        if prev is not None and seq > prev + 1:
            self.counters.seq_gaps += seq - prev - 1
        self.last_seq[channel] = seq
        hist = self.history[channel]
        utime = int(msg.utime)
        if hist and utime < hist[-1][0]:
            # Out of order (restarted producer or delayed packet): keep the history sorted.
            items = sorted([*hist, (utime, msg)], key=lambda p: p[0])
            hist.clear()
            hist.extend(items)
        else:
            hist.append((utime, msg))
        if spec.history:
            self.pending[channel].append(msg)
        return msg

    # -- scheduling ------------------------------------------------------------------------------
    def due(self, utime: int) -> bool:
        """Whether a tick at ``utime`` is one of this node's steps."""
        return self._period_us > 0 and utime % self._period_us == 0

    def required_utime(self, spec: Input, utime: int) -> int | None:
        """Lockstep: the producer tick this step must have seen (None: don't wait)."""
        if spec.period_s is None:
            return None
        p = to_utime(spec.period_s)
        if p <= 0:
            return None
        tick = (_selection_bound(spec, utime) // p) * p
        return tick if tick >= 0 else None

    def missing(self, utime: int, dead: Iterable[str] = (), shift_us: dict[str, int] | None = None) -> list[str]:
        """Inputs whose lockstep tick for ``utime`` has not arrived (excluding ``dead``);
        ``shift_us``: channels whose tick is due that much earlier (a delayed link)."""
        out = []
        for c, spec in self.inputs.items():
            need = self.required_utime(spec, utime - (shift_us or {}).get(c, 0))
            if need is None or c in dead:
                continue
            hist = self.history[c]
            if not hist or hist[-1][0] < need:
                out.append(c)
        return out

    # -- stepping --------------------------------------------------------------------------------
    def _select(self, utime: int) -> Inbox:
        latest: dict[str, Any] = {}
        ages: dict[str, float] = {}
        for c, spec in self.inputs.items():
            bound = _selection_bound(spec, utime)
            chosen = None
            for u, m in reversed(self.history[c]):
                if u <= bound:
                    chosen = (u, m)
                    break
            if chosen is None:
                latest[c] = None
                continue
            age = from_utime(utime - chosen[0])
            ages[c] = age
            if age > spec.max_age_s:
                latest[c] = None
                self.counters.stale += 1
            else:
                latest[c] = chosen[1]
        every = {}
        for c in self.pending:
            every[c] = [m for m in self.pending[c] if int(m.utime) <= utime]
            self.pending[c] = [m for m in self.pending[c] if int(m.utime) > utime]
        return Inbox(latest, ages, every)

    def step(self, utime: int) -> list[tuple[str, bytes]]:
        """Step the node at ``utime`` [µs]; returns encoded ``(channel, bytes)`` to publish."""
        t = from_utime(utime)
        cpu0 = time.process_time()
        inbox = self._select(utime)
        self.counters.steps += 1
        try:
            outputs = self.node.step(t, inbox)
            cpu1 = time.process_time()
            encoded = self._encode(outputs, utime)
            self.cpu_s["step"] += cpu1 - cpu0
            self.cpu_s["encode"] += time.process_time() - cpu1
        except Exception as exc:  # noqa: BLE001 - a node must never kill its loop
            self.counters.exceptions += 1
            self.last_error = f"step: {type(exc).__name__}: {exc}"
            self._log(f"{self.node.name}: {self.last_error}\n{traceback.format_exc(limit=3)}")
            encoded = self._safe(t, utime, self.last_error)
        if self.node.fallback:
            self.counters.fallbacks += 1
        return encoded

    def _safe(self, t: float, utime: int, reason: str) -> list[tuple[str, bytes]]:
        try:
            outputs = self.node.safe_output(t, reason)
            self.node.fallback = self.node.fallback or "safe_output"
            return self._encode(outputs, utime)
        except Exception as exc:  # noqa: BLE001
            self.last_error = f"safe_output: {type(exc).__name__}: {exc}"
            self._log(f"{self.node.name}: {self.last_error}")
            return []

    def _encode(self, outputs: dict[str, Any], utime: int) -> list[tuple[str, bytes]]:
        out: list[tuple[str, bytes]] = []
        for channel, value in outputs.items():
            for msg in value if isinstance(value, list) else [value]:
                if not wire.is_finite(msg):
                    raise ValueError(f"non-finite output on {channel}")
                if not msg.utime:
                    msg.utime = utime
                if channel not in self.node.passthrough:
                    msg.seq = self.out_seq[channel]
                    self.out_seq[channel] += 1
                out.append((channel, wire.encode(msg)))
        return out

    # -- status ----------------------------------------------------------------------------------
    def status_message(self, utime: int, pid: int, timings_ms: list[float],
                       rate_hz: float) -> msgs.node_status_t:
        c = self.counters
        s = msgs.node_status_t()
        s.utime = utime
        s.process = self.node.name
        s.pid = pid
        s.state = 2 if self.node.fallback else 1
        s.fallback = self.node.fallback
        s.steps = c.steps
        s.rate_hz = float(rate_hz)
        if timings_ms:
            arr = np.asarray(timings_ms)
            s.step_p50_ms = float(np.percentile(arr, 50))
            s.step_p99_ms = float(np.percentile(arr, 99))
            s.step_max_ms = float(arr.max())
        s.deadline_misses = c.deadline_misses
        s.received = c.received
        s.decode_errors = c.decode_errors
        s.nonfinite = c.nonfinite
        s.stale = c.stale
        # one garbled-but-valid seq (e.g. -2**63 then 2**63-1) adds ~2**64 gaps: saturate, or
        # encoding the status raises and kills the runner loop
        s.seq_gaps = min(c.seq_gaps, INT64_MAX)
        s.lockstep_timeouts = c.lockstep_timeouts
        s.exceptions = c.exceptions
        s.fallbacks = c.fallbacks
        values = {k: float(v) for k, v in self.node.status_values().items() if math.isfinite(float(v))}
        s.n_values = len(values)
        s.keys = list(values)
        s.values = list(values.values())
        return s
