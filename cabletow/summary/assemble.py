"""The summary dict: each subject's figures in the order of CONTRACTS.md, then the mission
verdict (:mod:`cabletow.verdict`). Every figure that cannot be computed is ``None``; the result
is JSON-serialisable (no NaN, no numpy scalars)."""

from __future__ import annotations

import functools
import os
from typing import Any

from cabletow import nodes
from cabletow import verdict as V
from cabletow.robot_link.summary import link_summary
from cabletow.summary.cables import cable_figures, clearance_figures
from cabletow.summary.load import LogData, collect
from cabletow.summary.observers import observer_summary
from cabletow.summary.px4 import px4_figures
from cabletow.summary.stack import (
    TIMING_FIELDS, exchange_figures, fault_summary, message_figures, plant_lag_figures, timing_figures,
)
from cabletow.summary.tracking import (
    crashed, fell, payload_figures, quadrotor_figures, quadruped_figures, tow_window, towing_figures,
)
from cabletow.summary.values import clean
from cabletow.unitree.summary import unitree_summary

COMPLETED_FRACTION = 0.99
"""A run is complete when its sim time reached this fraction of duration_s [-]."""

LAUNCHER_KEYS = ("launcher.completed", "launcher.exit_code", "launcher.reason", "launcher.wall_time_s",
                 "launcher.restarts", "launcher.split")
"""Keys ``cabletow sim`` adds to the summary it writes (not computable from the log alone)."""


def summarize(log_path: str | os.PathLike) -> dict[str, Any]:
    """The CONTRACTS summary of the run recorded in ``log_path`` (flat dotted keys)."""
    return compute(collect(log_path))


def compute(d: LogData) -> dict[str, Any]:
    """The summary dict from collected log data (see :func:`summarize`)."""
    tow = tow_window(d)
    s = run_figures(d)
    s.update(payload_figures(d))
    s.update(towing_figures(tow))
    s.update(quadruped_figures(d, tow))
    s.update(quadrotor_figures(d, tow))
    s.update(clearance_figures(d))
    s.update(cable_figures(d, tow.mask))
    s.update(observer_summary(d, tow))
    s.update(px4_figures(d))
    s.update(timing_figures(d))
    s.update(plant_lag_figures(d))
    s.update(message_figures(d))
    s.update(exchange_figures(d))
    s.update(link_summary(d.link_values))
    s.update(unitree_summary(d.link_values.get("unitree_link", {})))
    s["faults"] = fault_summary(d)
    s.update(mission_figures(d, s))
    return clean(s)


def run_figures(d: LogData) -> dict[str, Any]:
    """The run as a whole: scenario, log, sim and wall time, its record, and whether it completed
    (reached its duration, not interrupted, no fall or crash)."""
    sim_utime = d.sim_utime_max if d.sim_utime_max is not None else d.any_utime_max
    sim_time = sim_utime * 1e-6 if sim_utime is not None else None
    wall = (d.last_log_ns - d.first_log_ns) * 1e-9 if d.first_log_ns is not None else None
    interrupted = bool(d.run.get("interrupted"))
    if d.duration_s is None or sim_time is None:
        completed = None
    else:
        completed = bool(not interrupted and sim_time >= COMPLETED_FRACTION * d.duration_s
                         and not fell(d) and not crashed(d))
    return {
        "scenario": d.scenario_name,
        "log": os.path.basename(d.path),
        "log_truncated": d.truncated,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": (sim_time / wall) if (wall and sim_time is not None) else None,
        "duration_s": d.duration_s,
        "seed": d.run.get("seed"),
        "lockstep": d.run.get("lockstep"),
        "interrupted": interrupted,
        "completed": completed,
    }


def mission_figures(d: LogData, s: dict[str, Any]) -> dict[str, Any]:
    """``mission.phases`` and the verdict ``mission.succeeded`` from the figures in ``s``."""
    gt = d.gt
    if not gt:
        return {"mission.phases": {}, "mission.succeeded": None, "mission.failures": ["no ground truth"]}
    phases = V.mission_phases(gt["t"], gt["quadrotor.p"], s["towing.start_s"], s["towing.end_s"])
    landed = phases[-1].end_s is not None and V.stopped(gt["t"], gt["quadrotor.p"])
    ok, why = V.succeeded(completed=s["completed"], fell=s["quadruped.fell"], crashed=s["quadrotor.crashed"],
                          payload_error_m=s["payload.final_error_m"],
                          quadruped_stopped=V.stopped(gt["t"], gt["quadruped_com.p"]), landed=landed)
    return {"mission.phases": {p.name: p.to_dict() for p in phases}, "mission.succeeded": ok,
            "mission.failures": why}


@functools.cache
def known_keys() -> frozenset[str]:
    """Every scalar key a summary of a full run can hold (what a campaign criterion may name)."""
    empty = LogData(path="", metadata={}, run={}, scenario=None, scenario_name=None, duration_s=None)
    keys = set(compute(empty))
    keys |= {f"timing.{p}.{f}" for p in nodes.CONTROL_PROCESSES for f in TIMING_FIELDS}
    keys |= {f"timing.{p}.cpu_s" for p in (*nodes.CONTROL_PROCESSES, "sim_plant", "recorder")}
    keys |= {f"stack.cpu_cores.{c}" for c in ("quadruped", "quadrotor", "plant", "recorder")}
    return frozenset(keys | set(LAUNCHER_KEYS))
