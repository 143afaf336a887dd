"""How the process stack ran, from its own reports: each process's step timing, deadline
misses, restarts, fallbacks and CPU per phase (its STATUS channel); how far the sim plant fell
behind the wall clock (SIM_CLOCK against the recorder's stamps); messages recorded, lost
(sequence gaps) and undecodable; the trajectories exchanged between the robots; the faults
injected and what the stack did about each."""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from cabletow import channels
from cabletow.runtime.runner import CPU_PHASES
from cabletow.summary.load import EXCHANGE_CHANNELS, LogData
from cabletow.summary.values import finite

CPU_FIELDS = tuple(f"cpu_{phase}_ms" for phase in (*CPU_PHASES, "other"))
"""CPU per step by phase, from each process's STATUS (:func:`cabletow.runtime.runner.LcmRunner._add_cpu_figures`)."""
TIMING_FIELDS = ("p50_ms", "p99_ms", "max_ms", "deadline_misses", "restarts", "fallbacks", "seq_gaps",
                 "lockstep_timeouts", "exceptions", "reports", *CPU_FIELDS)
"""The per-process keys ``timing.<process>.<field>`` of a summary."""
LAG_WINDOW_S = 1.0
"""Sim time over which the plant's lag growth is measured [s]."""
KEPT_REAL_TIME_S = 0.001
"""Largest lag growth over one window that still counts as keeping real time: one physics
step of the plant [s]."""


def percentile(values: list[float], q: float) -> float | None:
    v = np.asarray([x for x in values if finite(x) is not None], dtype=float)
    return float(np.percentile(v, q)) if v.size else None


def last_per_pid(rows: list[dict[str, Any]], field_names: tuple[str, ...]) -> int:
    """Sum of ``field_names`` over each process instance's (pid's) last STATUS report: the
    counters are cumulative per instance."""
    last: dict[int, dict[str, Any]] = {}
    for r in rows:
        last[r["pid"]] = r
    return int(sum(sum(r[f] for f in field_names) for r in last.values()))


def timing_figures(d: LogData) -> dict[str, Any]:
    """``timing.<process>.<field>`` for every process that reported STATUS."""
    s: dict[str, Any] = {}
    for ch in sorted(d.status):
        rows = d.status[ch]
        proc = next((r["process"] for r in reversed(rows) if r["process"]), "") \
            or ch[len(channels.STATUS_PREFIX):].lower()
        s.update({f"timing.{proc}.{k}": v for k, v in _process_timing(rows).items()})
    return s


def _process_timing(rows: list[dict[str, Any]]) -> dict[str, Any]:
    timed = [r for r in rows if r["max"] > 0.0]
    s: dict[str, Any] = {
        "p50_ms": percentile([r["p50"] for r in timed], 50),
        "p99_ms": percentile([r["p99"] for r in timed], 99),
        "max_ms": max((r["max"] for r in timed), default=None),
        "deadline_misses": last_per_pid(rows, ("deadline_misses",)),
        "restarts": max(len({r["pid"] for r in rows}) - 1, 0),
        "fallbacks": last_per_pid(rows, ("fallbacks",)),
        "seq_gaps": last_per_pid(rows, ("seq_gaps",)),
        "lockstep_timeouts": last_per_pid(rows, ("lockstep_timeouts",)),
        "exceptions": last_per_pid(rows, ("exceptions",)),
        "reports": len(rows),
    }
    for phase in CPU_FIELDS:  # mean over the reports after the first (which covers no step)
        per_report = [r["cpu"][phase] for r in rows[1:] if phase in r.get("cpu", {})]
        s[phase] = float(np.mean(per_report)) if per_report else None
    return s


def plant_lag_figures(d: LogData) -> dict[str, Any]:
    """``plant.*``: how far the sim plant's time fell behind the wall clock.

    lag(t) = (wall − wall₀) − (t − t₀) over SIM_CLOCK's ticks, t its ``utime`` and wall the
    recorder's stamp of it, both from the first tick. In real-time mode the plant paces physics
    on the wall clock, so a lag that grows is a plant that cannot keep up; in lockstep it grows
    by 1/realtime_factor − 1 per second of sim time. The recorder stamps a message when it
    handles it, which is late by up to its batching period (it wakes every 5 ms) and never
    early, so each window of sim time is represented by the floor (minimum) of its lags: the
    promptly stamped ticks; the growth over a window is the change of that floor from the
    previous window, per second of sim time (windows with no tick are spanned)."""
    s: dict[str, Any] = {"plant.final_lag_s": None, "plant.max_lag_growth_s_per_s": None,
                         "plant.behind_fraction": None, "plant.lag_windows": 0}
    utime, log_ns = d.clock.get("utime"), d.clock.get("log_ns")
    if utime is None or utime.size < 2:
        return s
    sim_us = utime - utime[0]  # int64 differences first: a ns stamp has 19 digits
    lag = (log_ns - log_ns[0]) * 1e-9 - sim_us * 1e-6
    window = sim_us // round(LAG_WINDOW_S * 1e6)
    first = np.flatnonzero(np.r_[True, np.diff(window) > 0])  # each window's first tick (sorted)
    floor = np.minimum.reduceat(lag, first)
    growth = np.diff(floor) / (np.diff(window[first]) * LAG_WINDOW_S)
    s["plant.final_lag_s"] = float(lag[-1])
    s["plant.lag_windows"] = int(growth.size)
    if growth.size:
        s["plant.max_lag_growth_s_per_s"] = float(np.max(growth))
        s["plant.behind_fraction"] = float(np.mean(growth * LAG_WINDOW_S > KEPT_REAL_TIME_S))
    return s


def message_figures(d: LogData) -> dict[str, Any]:
    """``messages.*``: recorded, lost (seq gaps), rejected by the nodes, undecodable in the log."""
    s: dict[str, Any] = {
        "messages.recorded": d.messages,
        "messages.dropped": int(sum(d.dropped_by_channel.values())),
        "messages.decode_errors": sum(last_per_pid(rows, ("decode_errors", "nonfinite"))
                                      for rows in d.status.values()),
        "messages.undecodable_in_log": d.undecodable,
    }
    for ch in sorted(d.dropped_by_channel):
        if d.dropped_by_channel[ch]:
            s[f"messages.dropped_by_channel.{ch}"] = d.dropped_by_channel[ch]
    for ch in sorted(d.undecodable_by_channel):
        s[f"messages.undecodable_by_channel.{ch}"] = d.undecodable_by_channel[ch]
    return s


def exchange_figures(d: LogData) -> dict[str, Any]:
    """Count and largest gaps (sim and wall clock) of the trajectories the robots exchange."""
    s: dict[str, Any] = {}
    for ch in EXCHANGE_CHANNELS:
        ut = np.asarray(d.exchange.get(ch, {}).get("utime", []), dtype=float) * 1e-6
        ln = np.asarray(d.exchange.get(ch, {}).get("log_ns", []), dtype=float) * 1e-9
        s[f"exchange.{ch}.count"] = int(ut.size)
        s[f"exchange.{ch}.max_gap_s"] = float(np.max(np.diff(ut))) if ut.size > 1 else None
        s[f"exchange.{ch}.max_wall_gap_s"] = float(np.max(np.diff(ln))) if ln.size > 1 else None
    return s


def fault_summary(d: LogData) -> list[dict[str, Any]]:
    """One entry per fault spec (from FAULT_EVENT; specs only named in the run record get
    injected_at_s None). Events with an empty spec go to the latest fault injected before them."""
    order, ev_by = _events_by_spec(d)
    for spec in d.run.get("faults", []):
        if spec not in ev_by:
            order.append(spec)
            ev_by[spec] = []
    return [_fault_entry(spec, ev_by[spec]) for spec in order]


def _events_by_spec(d: LogData) -> tuple[list[str], dict[str, list[dict[str, Any]]]]:
    order: list[str] = []
    ev_by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    events = sorted(d.fault_events, key=lambda e: e["t"])
    injected_times = [(e["t"], e["spec"]) for e in events if e["spec"] and e["kind"] == "injected"]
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
    return order, ev_by


def _fault_entry(spec: str, evs: list[dict[str, Any]]) -> dict[str, Any]:
    def first(kind: str) -> dict[str, Any] | None:
        return next((e for e in evs if e["kind"] == kind), None)

    inj, det, fb, rec = first("injected"), first("detected"), first("fallback"), first("recovered")
    return {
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
    }
