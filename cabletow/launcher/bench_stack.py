"""``stack.realtime_factor``: the full stack in lockstep, sim time over wall time.

:func:`bench_stack` (called by ``cabletow bench`` as ``cabletow.launcher.bench_stack()``)
runs ``cabletow sim indoor --duration 10`` with all seven control processes in a private
network namespace and returns ``{"stack.realtime_factor": {...}}`` (with each process's CPU
per step by phase under ``cpu_ms_per_step``) and ``stack.cpu_cores.<computer>`` (the CPU each
computer's processes spent per second of sim time: the cores it needs at real time). The figures come from the
log: the receive times of SIM_CLOCK ticks give, per window of 1 s of sim time, the ratio
sim / wall. ``p50`` is the median window; ``p99`` the slow tail (99 % of the windows ran at
least that fast); ``overall`` = total sim time / total wall time of the ticking phase.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from typing import Any

WINDOW_S = 1.0


def window_factors(ticks: list[tuple[int, int]], window_s: float = WINDOW_S) -> list[float]:
    """[(sim utime [us], wall log time [ns])] -> sim/wall per ``window_s`` of sim time."""
    out: list[float] = []
    if not ticks:
        return out
    ticks = sorted(ticks)
    u0, w0 = ticks[0]
    for u, w in ticks[1:]:
        if (u - u0) / 1e6 >= window_s - 1e-9:
            if w > w0:
                out.append(((u - u0) / 1e6) / ((w - w0) / 1e9))
            u0, w0 = u, w
    return out


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    import numpy as np
    return float(np.percentile(np.asarray(values), q))


def bench_stack(duration_s: float = 10.0, scenario: str = "indoor",
                processes: tuple[str, ...] | None = None) -> dict[str, dict[str, Any]]:
    from cabletow import msgs, nodes
    from cabletow.launcher.run import launch
    from cabletow.launcher.settings import build_config
    from cabletow.mcaplog.reader import iter_lcm_messages
    from cabletow.summary import CPU_FIELDS

    names = tuple(processes or nodes.CONTROL_PROCESSES)
    missing = [n for n in names if importlib.util.find_spec(nodes.REGISTRY[n].module) is None]
    if missing:
        raise ImportError(f"node modules not available: {', '.join(missing)}")
    with tempfile.TemporaryDirectory(prefix="cabletow-bench-") as d:
        log = os.path.join(d, "stack.mcap")
        cfg = build_config(scenario, duration_s=duration_s, lockstep=True, log_path=log,
                           processes=",".join(names))
        result = launch(cfg, log=lambda s: None, quiet=True)
        if not os.path.exists(log):
            raise RuntimeError(f"stack run wrote no log (exit {result.exit_code})")
        ticks = [(msgs.sim_clock_t.decode(m.data).utime, m.publish_time_ns)
                 for m in iter_lcm_messages(log, ["SIM_CLOCK"])]
        timeouts: dict[str, int] = {}
        for m in iter_lcm_messages(log, [f"STATUS_{n.upper()}" for n in names]):
            st = msgs.node_status_t.decode(m.data)
            timeouts[st.process] = max(timeouts.get(st.process, 0), int(st.lockstep_timeouts))
    factors = window_factors(ticks)
    sim_s = (ticks[-1][0] - ticks[0][0]) / 1e6 if len(ticks) > 1 else 0.0
    wall_s = (ticks[-1][1] - ticks[0][1]) / 1e9 if len(ticks) > 1 else 0.0
    s = result.summary
    entry = {
        "p50": _percentile(factors, 50), "p99": _percentile(factors, 1), "unit": "x realtime",
        "overall": sim_s / wall_s if wall_s > 0 else None, "sim_s": sim_s, "wall_s": wall_s,
        "windows": len(factors), "window_s": WINDOW_S, "scenario": scenario, "lockstep": True,
        "processes": list(names), "cpus": os.cpu_count(), "exit_code": result.exit_code,
        "lockstep_timeouts": timeouts,
        "launcher_wall_s": s.get("launcher.wall_time_s"),
    }
    out = {"stack.realtime_factor": entry}
    for computer in ("quadruped", "quadrotor", "plant", "recorder"):
        cores = s.get(f"stack.cpu_cores.{computer}")
        # one figure per run (CPU seconds over sim seconds): p50 and p99 are that figure
        out[f"stack.cpu_cores.{computer}"] = {"p50": cores, "p99": cores, "unit": "cores at real time",
                                              "sim_s": sim_s, "scenario": scenario, "cpus": os.cpu_count()}
    per_step = {p: {f: s.get(f"timing.{p}.{f}") for f in CPU_FIELDS} for p in names}
    entry["cpu_ms_per_step"] = per_step
    return out
