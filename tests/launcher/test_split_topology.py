"""The --split topology on this kernel: addresses, multicast routes, and that the Wi-Fi
qdisc of the netem backend sees robot<->robot packets only (pfifo stands in for netem where
the kernel lacks it, so the u32 scoping is checked either way)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from cabletow.launcher import split
from cabletow.launcher.settings import LinkSettings

pytestmark = [pytest.mark.netns,
              pytest.mark.needs("split")]

SEND = ("import socket,sys; s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM); "
        "s.setsockopt(socket.IPPROTO_IP,socket.IP_MULTICAST_TTL,1); "
        "[s.sendto(b'LC02\\0\\0\\0\\1X\\0p',('239.255.76.67',7667)) for _ in range(int(sys.argv[1]))]")


def send_from(ns: str, n: int) -> None:
    subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", SEND, str(n)], check=True, timeout=30)


def class_packets(ns: str, dev: str) -> dict[str, int]:
    out = subprocess.run(["tc", "-s", "-n", ns, "class", "show", "dev", dev], capture_output=True, text=True).stdout
    counts = {}
    for m in re.finditer(r"class htb (\S+) .*?Sent \d+ bytes (\d+) pkt", out, re.S):
        counts[m.group(1)] = int(m.group(2))
    return counts


def test_netem_backend_degrades_only_robot_to_robot_packets(monkeypatch) -> None:
    if not split.netem_available():
        monkeypatch.setattr(split, "netem_args", lambda link: ["pfifo"])
    topo = split.Topology(f"ctw{os.getpid()}", "netem", LinkSettings(delay_ms=1.0, jitter_ms=0.0, loss=0.0))
    try:
        topo._build()
        qp_ns, qr_ns = topo.ns("quadruped"), topo.ns("quadrotor")
        addr = subprocess.run(["ip", "-n", qp_ns, "-4", "addr"], capture_output=True, text=True).stdout
        assert split.QUADRUPED_IP in addr
        route = subprocess.run(["ip", "-n", qr_ns, "route", "show", "224.0.0.0/4"], capture_output=True, text=True).stdout
        assert "dev eth0" in route
        base_qr, base_qp = class_packets(topo.hub, "qr"), class_packets(topo.hub, "qp")
        send_from(qp_ns, 20)   # quadruped -> (bridge) -> quadrotor: through the Wi-Fi class
        send_from(topo.hub, 30)  # plant -> both robots: wired, never through it
        qr, qp = class_packets(topo.hub, "qr"), class_packets(topo.hub, "qp")
        assert qr["1:2"] - base_qr.get("1:2", 0) == 20
        assert qr["1:1"] - base_qr.get("1:1", 0) >= 30
        assert qp.get("1:2", 0) - base_qp.get("1:2", 0) == 0
        assert qp["1:1"] - base_qp.get("1:1", 0) >= 30
    finally:
        topo.destroy()
    assert not [n for n in split.netns_names() if n.startswith(f"ctw{os.getpid()}-")]


def test_relay_backend_isolates_the_robots_on_the_bridge() -> None:
    topo = split.Topology(f"ctw{os.getpid()}", "relay", LinkSettings())
    try:
        topo._build()
        out = subprocess.run(["bridge", "-n", topo.hub, "-d", "link", "show"], capture_output=True, text=True).stdout
        assert out.count("isolated on") == 2
    finally:
        topo.destroy()
    assert not [n for n in split.netns_names() if n.startswith(f"ctw{os.getpid()}-")]


def test_netem_arguments() -> None:
    assert split.netem_args(LinkSettings(50, 20, 0.1)) == ["netem", "delay", "50ms", "20ms", "loss", "10%"]
    assert split.netem_args(LinkSettings(5, 0, 0)) == ["netem", "delay", "5ms"]
