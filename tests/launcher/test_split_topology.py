"""The --split topology on this kernel: the robots meet only through the Wi-Fi access point,
multicast sent onto the Wi-Fi reaches no robot's bus, the netem backend's qdiscs sit on the
Wi-Fi ports (pfifo stands in for netem where the kernel lacks it)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cabletow.launcher import split
from cabletow.launcher.settings import LinkSettings

pytestmark = [pytest.mark.netns,
              pytest.mark.needs("split")]

# A receiver joined to the LCM group the way LCM joins it (INADDR_ANY: the route's interface).
RECEIVE = ("import socket,struct,sys; s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM); "
           "s.setsockopt(socket.SOL_SOCKET,socket.SO_REUSEADDR,1); s.bind(('',7667)); "
           "s.setsockopt(socket.IPPROTO_IP,socket.IP_ADD_MEMBERSHIP,struct.pack('4s4s',socket.inet_aton('239.255.76.67'),"
           "socket.inet_aton('0.0.0.0'))); s.settimeout(float(sys.argv[1])); n=0\n"
           "try:\n while True: s.recv(100); n+=1\nexcept socket.timeout: pass\nprint(n)")
SEND_MCAST = ("import socket,sys,time; s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM); "
              "s.setsockopt(socket.IPPROTO_IP,socket.IP_MULTICAST_TTL,1); time.sleep(0.5); "
              "[s.sendto(b'LC02\\0\\0\\0\\1X\\0p',('239.255.76.67',7667)) for _ in range(int(sys.argv[1]))]")
SEND_UDP = ("import socket,sys; s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM); "
            "[s.sendto(b'x',(sys.argv[1],17600)) for _ in range(20)]")
RECEIVE_UDP = ("import socket,sys; s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM); s.bind(('',17600)); "
               "s.settimeout(float(sys.argv[1])); n=0\n"
               "try:\n while True: s.recv(100); n+=1\nexcept socket.timeout: pass\nprint(n)")


def in_ns(ns: str, code: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-c", code, *args],
                            stdout=subprocess.PIPE, text=True)


def received(receiver: subprocess.Popen) -> int:
    return int(receiver.communicate(timeout=30)[0].strip())


@pytest.fixture
def topo():
    t = split.Topology(f"ctw{os.getpid()}", "relay", LinkSettings())
    try:
        t._build()
        yield t
    finally:
        t.destroy()
    assert not [n for n in split.netns_names() if n.startswith(f"ctw{os.getpid()}-")]


def test_robots_are_isolated_on_both_bridges_and_have_their_addresses(topo) -> None:
    wired = subprocess.run(["bridge", "-n", topo.hub, "-d", "link", "show"], capture_output=True, text=True).stdout
    air = subprocess.run(["bridge", "-n", topo.ns("wifi"), "-d", "link", "show"], capture_output=True, text=True).stdout
    assert wired.count("isolated on") == 2
    assert air.count("isolated on") == 2 and air.count("isolated off") == 1  # the intruder is not
    for side in ("quadruped", "quadrotor"):
        addr = subprocess.run(["ip", "-n", topo.ns(side), "-4", "addr"], capture_output=True, text=True).stdout
        assert split.ADDRESSES[side] in addr and split.WIFI_ADDRESSES[side] in addr
        route = subprocess.run(["ip", "-n", topo.ns(side), "route", "show", "224.0.0.0/4"],
                               capture_output=True, text=True).stdout
        assert "dev eth0" in route and "wlan0" not in route


def test_multicast_onto_the_wifi_reaches_no_robot_bus_the_plants_does(topo) -> None:
    rx = in_ns(topo.ns("quadrotor"), RECEIVE, "2.5")
    in_ns(topo.ns("intruder"), SEND_MCAST, "30").wait(timeout=30)
    assert received(rx) == 0
    rx = in_ns(topo.ns("quadrotor"), RECEIVE, "2.5")
    in_ns(topo.hub, SEND_MCAST, "30").wait(timeout=30)
    assert received(rx) == 30  # the control: the same frames on the wired side are heard


def test_robots_reach_each_other_only_through_the_access_point(topo) -> None:
    rx = in_ns(topo.ns("quadrotor"), RECEIVE_UDP, "2.0")
    in_ns(topo.ns("quadruped"), "import time; time.sleep(0.5)\n" + SEND_UDP, split.WIFI_ADDRESSES["quadrotor"]).wait(30)
    assert received(rx) == 0  # isolated ports: not directly
    rx = in_ns(topo.ns("quadrotor"), RECEIVE_UDP, "2.0")
    in_ns(topo.ns("intruder"), "import time; time.sleep(0.5)\n" + SEND_UDP, split.WIFI_ADDRESSES["quadrotor"]).wait(30)
    assert received(rx) == 20  # anyone else on the Wi-Fi can reach the link's port: hence the MAC


def test_netem_backend_puts_its_qdisc_on_the_wifi_ports(monkeypatch) -> None:
    if not split.netem_available():
        monkeypatch.setattr(split, "netem_args", lambda link: ["pfifo"])
    t = split.Topology(f"ctw{os.getpid()}", "netem", LinkSettings(delay_ms=1.0, jitter_ms=0.0, loss=0.0))
    try:
        t._build()
        shown = t.qdisc_show()
        assert shown.count("netem" if split.netem_available() else "pfifo") == 2
    finally:
        t.destroy()


def test_netem_arguments() -> None:
    assert split.netem_args(LinkSettings(50, 20, 0.1)) == ["netem", "delay", "50ms", "20ms", "loss", "10%"]
    assert split.netem_args(LinkSettings(5, 0, 0)) == ["netem", "delay", "5ms"]
