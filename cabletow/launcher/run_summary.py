"""The figures of a run that only the launcher knows: each process's CPU, the emulated Wi-Fi's.

``cpu_summary``: ``timing.<process>.cpu_s`` (user + system CPU of all its runs from the sim
plant's first tick on, read from /proc: start-up is not counted) and ``stack.cpu_cores.<computer>``: the CPU seconds each computer's processes spent per
second of sim time, i.e. the cores it needs to keep real time (lockstep waits block, they cost
nothing). Computers: ``quadruped`` and ``quadrotor`` (their control processes, and their links
in a ``--split`` run), ``plant`` (the sim plant) and ``recorder``.
"""

from __future__ import annotations

from typing import Any

from cabletow.launcher.settings import RunConfig, SIDES
from cabletow.launcher.split import Topology

COMPUTERS = ("quadruped", "quadrotor", "plant", "recorder")


def cpu_summary(cpu_s: dict[str, float], sides: dict[str, str], sim_time_s: float | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    per_computer = dict.fromkeys(COMPUTERS, 0.0)
    for name, seconds in sorted(cpu_s.items()):
        out[f"timing.{name}.cpu_s"] = round(seconds, 2)
        computer = {"sim_plant": "plant", "recorder": "recorder"}.get(name) or sides.get(name) or SIDES.get(name)
        if computer in per_computer:
            per_computer[computer] += seconds
    for computer, seconds in per_computer.items():
        out[f"stack.cpu_cores.{computer}"] = round(seconds / sim_time_s, 3) if sim_time_s else None
    return out


def wifi_summary(air: dict[str, Any], topo: Topology, cfg: RunConfig, sim_time_s: float | None) -> dict[str, Any]:
    """The emulated Wi-Fi's figures: settings, traffic each way, what the intruder sent."""
    out: dict[str, Any] = {"link.backend": topo.backend, "link.delay_ms": cfg.link.delay_ms,
                           "link.jitter_ms": cfg.link.jitter_ms, "link.loss": cfg.link.loss}
    per_s = 1.0 / sim_time_s if sim_time_s else None
    for direction, st in air.get("wifi", {}).items():
        pre = f"link.wifi.{direction}."
        out[pre + "datagrams"] = st.get("datagrams")
        out[pre + "bytes"] = st.get("bytes")
        out[pre + "dropped"] = st.get("dropped")
        out[pre + "mean_delay_ms"] = st.get("mean_delay_ms")
        out[pre + "channels"] = st.get("channels", {})
        if per_s is not None:
            out[pre + "datagrams_per_s"] = round(st.get("datagrams", 0) * per_s, 2)
            out[pre + "bytes_per_s"] = round(st.get("bytes", 0) * per_s, 1)
    forged, replayed = air.get("forged", {}), air.get("replayed", {})
    out["link.intruder.forged"] = forged
    out["link.intruder.forged_unicast"] = sum(v for k, v in forged.items() if k.endswith(".unicast"))
    out["link.intruder.forged_multicast"] = sum(v for k, v in forged.items() if k.endswith(".multicast"))
    out["link.intruder.replayed"] = sum(v for k, v in replayed.items() if "." not in k)
    return out
