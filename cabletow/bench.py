"""``cabletow bench``: the benchmark suite (CONTRACTS.md "Benchmark JSON").

Each entry is a function returning ``{"p50", "p99", "unit", ...conditions}``; entries whose
module is not importable (an optional extra missing) are reported as skipped with the reason.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from typing import Callable

from cabletow.runtime import netns


def _lcm_hop() -> dict:
    cmd = netns.in_private_netns([sys.executable, "-m", "cabletow.bench_lcm"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _lazy(module: str, func: str, *args, **kwargs) -> Callable[[], dict]:
    def run() -> dict:
        return getattr(importlib.import_module(module), func)(*args, **kwargs)
    return run


ENTRIES: dict[str, Callable[[], dict]] = {
    "lcm.hop_latency": _lcm_hop,
    # sustained: 20 000 msg/s for 60 s, zero loss expected (lost, udp_rcvbuf_errors in --json)
    "recorder.throughput": _lazy("cabletow.mcaplog.recorder", "bench_recorder_throughput",
                                 rate_hz=20_000.0, duration_s=60.0),
    "sim.step": _lazy("cabletow.sim.plant", "bench_sim_step"),
    "quadruped_observer.step": _lazy("cabletow.quadruped.observer", "bench_quadruped_observer"),
    "estimator.step": _lazy("cabletow.quadruped.estimator", "bench_estimator"),
    # the feet's forces from the joint torques, also in the estimator process (per LOW_STATE)
    "contact_forces.update": _lazy("cabletow.quadruped.contact_forces", "bench_contact_forces"),
    "quadruped_wbc.step": _lazy("cabletow.quadruped.wbc", "bench_wbc"),
    "quadrotor_observer.step": _lazy("cabletow.quadrotor.mpc_casadi", "bench_quadrotor_observer"),
    "unitree_link.step": _lazy("cabletow.unitree.bench", "bench_unitree_link"),
}
MULTI: dict[str, Callable[[], dict]] = {
    # functions returning several entries at once (solve + ratio against CasADi/IPOPT)
    "quadruped_mpc": _lazy("cabletow.quadruped.mpc_casadi", "bench_quadruped_mpc"),
    "quadrotor_mpc": _lazy("cabletow.quadrotor.mpc_casadi", "bench_quadrotor_mpc"),
    "stack": _lazy("cabletow.launcher", "bench_stack"),
    "link": _lazy("cabletow.robot_link.bench", "bench_link"),
}


def run_all(only: list[str] | None = None, progress: Callable[[str], None] = print) -> dict[str, dict]:
    results: dict[str, dict] = {}
    for name, fn in list(ENTRIES.items()) + list(MULTI.items()):
        if only and not any(name.startswith(o) or o.startswith(name) for o in only):
            continue
        progress(f"bench {name} ...")
        try:
            out = fn()
        except (ImportError, AttributeError) as exc:
            results[name] = {"skipped": f"{type(exc).__name__}: {exc}"}
            continue
        except Exception as exc:  # noqa: BLE001 - one failing bench must not hide the rest
            results[name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        if name in MULTI or ("p50" not in out and out and all(isinstance(v, dict) for v in out.values())):
            results.update(out)
        else:
            results[name] = out
    return results
