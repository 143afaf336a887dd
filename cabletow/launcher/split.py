"""``sim --split``: each robot's processes in its own network namespace, joined by Wi-Fi.

Topology (named namespaces, unique per launcher pid, created by root with iproute2)::

      ctw<pid>-quadruped            ctw<pid>-plant                 ctw<pid>-quadrotor
    [ quadruped_*, its link ]  [ sim_plant, recorder, launcher ]  [ quadrotor_*, px4_link, its link ]
      eth0 10.213.0.2  ---- qp ==== br0 10.213.0.1 ==== qr ----  eth0 10.213.0.3
      wlan0 10.214.0.2 ----+                                +---- wlan0 10.214.0.3
                           |        ctw<pid>-wifi            |
                           +- wq ==== wl0 10.214.0.1 ==== wr -+    (the access point)
                                        ||
                                        wx ---- wlan0 10.214.0.66   ctw<pid>-intruder

* Wired (each robot's own hardware, i.e. the plant): every robot reaches the plant's bridge
  undegraded: LCM multicast (``ttl=1``, route 224.0.0.0/4 on eth0 only) and MAVLink (px4_link
  <-> the plant's PX4 emulator, unicast 10.213.0.3:14540 <-> 10.213.0.1:14580). The two robot
  ports are isolated on that bridge (``bridge link set isolated on``): the robots never hear
  each other's bus.
* Wi-Fi: what one robot tells the other goes through its robot link (signed unicast UDP,
  :mod:`cabletow.robot_link`) to the access point (:mod:`cabletow.launcher.wifi`) in the Wi-Fi
  namespace, which forwards it to the other robot's link. The robot ports on ``wl0`` are
  isolated too, so every datagram passes the access point. Delay, jitter and loss come from
  one of two backends: ``netem`` (kernel ``tc netem`` on the ``wl0`` ports towards each robot)
  or ``relay`` (the access point itself, when the kernel lacks netem, ``CONFIG_NET_SCH_NETEM``).
  No robot joins the LCM group on wlan0, so multicast sent onto the Wi-Fi reaches no bus.
* The intruder's namespace is on the Wi-Fi without the key (the ``forge`` and ``replay``
  faults).

Cleanup: :meth:`Topology.destroy` deletes the namespaces (veths and bridges go with them); the
CLI calls it in ``finally`` and on signals, and :func:`cleanup_stale` removes namespaces left by
a launcher that was SIGKILLed (its pid no longer exists).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass

from cabletow.launcher.settings import LinkSettings
from cabletow.unitree.protocol import LOCAL_PORT, ROBOT_PORT

WIFI_SUBNET = "10.214.0"
AP_IP, INTRUDER_IP = f"{WIFI_SUBNET}.1", f"{WIFI_SUBNET}.66"
WIFI_ADDRESSES = {"quadruped": f"{WIFI_SUBNET}.2", "quadrotor": f"{WIFI_SUBNET}.3"}
WIFI_PORTS = {"quadruped": "wq", "quadrotor": "wr"}
"""Bridge port (in the Wi-Fi namespace) towards each robot."""
WIFI_IFACE, WIFI_BRIDGE = "wlan0", "wl0"
AP_PORTS = {"quadruped": 17610, "quadrotor": 17611}
"""The access point's port for datagrams *from* each robot (forwarded to the other)."""
LINK_PORT = 17600
SUBNET = "10.213.0"
PREFIX_LEN = 24
HUB_IP, QUADRUPED_IP, QUADROTOR_IP = f"{SUBNET}.1", f"{SUBNET}.2", f"{SUBNET}.3"
ADDRESSES = {"plant": HUB_IP, "quadruped": QUADRUPED_IP, "quadrotor": QUADROTOR_IP}
PORTS = {"quadruped": "qp", "quadrotor": "qr"}
"""Bridge port (in the plant namespace) towards each robot."""
ROBOT_IFACE = "eth0"
BRIDGE = "br0"
MCAST_ROUTE = "224.0.0.0/4"
LCM_GROUP, LCM_PORT = "239.255.76.67", 7667
PX4_EMULATOR_PORT, PX4_LINK_PORT = 14580, 14540
A1_EMULATOR_PORT, UNITREE_LINK_PORT = ROBOT_PORT, LOCAL_PORT
_NAME_RE = re.compile(r"^ctw(\d+)-(plant|quadruped|quadrotor|wifi|intruder|probe)$")


class SplitError(RuntimeError):
    """The split topology cannot be built here (message for the user)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise SplitError(f"`ip {' '.join(args)}` failed: {r.stderr.strip()}")
    return r


def _run(argv: list[str], check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(argv, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise SplitError(f"`{' '.join(argv)}` failed: {r.stderr.strip()}")
    return r


def requirements_error() -> str | None:
    """Why --split cannot run here, or None."""
    if os.geteuid() != 0:
        return "--split needs root (it creates named network namespaces, veths and a bridge)"
    for tool in ("ip", "tc", "bridge"):
        if not shutil.which(tool):
            return f"--split needs iproute2's `{tool}`"
    return None


def netns_names() -> list[str]:
    r = _ip("netns", "list", check=False)
    return [line.split()[0] for line in r.stdout.splitlines() if line.strip()]


def cleanup_stale() -> list[str]:
    """Delete ctw<pid>-* namespaces whose launcher pid is gone; returns their names."""
    removed = []
    for name in netns_names():
        m = _NAME_RE.match(name)
        if m and not os.path.exists(f"/proc/{m.group(1)}"):
            _ip("netns", "del", name, check=False)
            removed.append(name)
    return removed


def netem_available() -> bool:
    """Whether this kernel has the netem qdisc (probed on a throw-away namespace)."""
    name = f"ctw{os.getpid()}-probe"
    try:
        if _ip("netns", "add", name, check=False).returncode != 0:
            return False
        _ip("-n", name, "link", "add", "p0", "type", "veth", "peer", "name", "p1", check=False)
        r = _run(["tc", "-n", name, "qdisc", "add", "dev", "p0", "root", "netem", "delay", "1ms"], check=False)
        return r.returncode == 0
    finally:
        _ip("netns", "del", name, check=False)


def netem_args(link: LinkSettings) -> list[str]:
    args = ["netem", "delay", f"{link.delay_ms:g}ms"]
    if link.jitter_ms > 0:
        args.append(f"{link.jitter_ms:g}ms")
    if link.loss > 0:
        args += ["loss", f"{link.loss * 100:g}%"]
    return args


@dataclass
class Topology:
    prefix: str
    backend: str
    """netem | relay."""
    link: LinkSettings
    created: bool = False

    @property
    def hub(self) -> str:
        return f"{self.prefix}-plant"

    def ns(self, side: str) -> str:
        return f"{self.prefix}-{side}"

    @property
    def names(self) -> list[str]:
        return [self.hub, self.ns("quadruped"), self.ns("quadrotor"), self.ns("wifi"), self.ns("intruder")]

    def to_json(self) -> str:
        d = dataclasses.asdict(self)
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> "Topology":
        d = json.loads(text)
        d["link"] = LinkSettings(**d["link"])
        return cls(**d)

    def describe(self) -> dict[str, str]:
        return {
            "backend": self.backend, "delay_ms": f"{self.link.delay_ms:g}",
            "jitter_ms": f"{self.link.jitter_ms:g}", "loss": f"{self.link.loss:g}",
            "namespaces": json.dumps({"plant": self.hub, **{n: self.ns(n) for n in
                                                            ("quadruped", "quadrotor", "wifi", "intruder")}}),
            "addresses": json.dumps({**ADDRESSES, "wifi": {**WIFI_ADDRESSES, "ap": AP_IP, "intruder": INTRUDER_IP}}),
            "scope": "robot<->robot only, through each robot's link (plant<->robot traffic not degraded)",
        }

    # -- build / tear down ---------------------------------------------------------------
    @classmethod
    def create(cls, link: LinkSettings, pid: int | None = None) -> "Topology":
        err = requirements_error()
        if err:
            raise SplitError(err)
        cleanup_stale()
        backend = link.backend
        if backend == "auto":
            backend = "netem" if netem_available() else "relay"
        elif backend == "netem" and not netem_available():
            raise SplitError("link.backend=netem: this kernel has no netem qdisc (CONFIG_NET_SCH_NETEM); "
                             "use link.backend=relay or auto")
        topo = cls(f"ctw{pid or os.getpid()}", backend, link)
        try:
            topo._build()
        except BaseException:
            topo.destroy()
            raise
        return topo

    def _build(self) -> None:
        hub = self.hub
        for name in self.names:
            _ip("netns", "add", name)
            self.created = True
            _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", hub, "link", "add", BRIDGE, "type", "bridge", "mcast_snooping", "0")
        for side, port in PORTS.items():
            robot = self.ns(side)
            _ip("-n", hub, "link", "add", port, "type", "veth", "peer", "name", ROBOT_IFACE, "netns", robot)
            _ip("-n", hub, "link", "set", port, "master", BRIDGE)
            _ip("-n", hub, "link", "set", port, "up")
            _run(["bridge", "-n", hub, "link", "set", "dev", port, "isolated", "on"])
            _ip("-n", robot, "addr", "add", f"{ADDRESSES[side]}/{PREFIX_LEN}", "dev", ROBOT_IFACE)
            _ip("-n", robot, "link", "set", ROBOT_IFACE, "up")
            _ip("-n", robot, "route", "add", MCAST_ROUTE, "dev", ROBOT_IFACE)
        _ip("-n", hub, "addr", "add", f"{HUB_IP}/{PREFIX_LEN}", "dev", BRIDGE)
        _ip("-n", hub, "link", "set", BRIDGE, "up")
        _ip("-n", hub, "route", "add", MCAST_ROUTE, "dev", BRIDGE)
        self._build_wifi()
        if self.backend == "netem":
            self._netem()

    def _build_wifi(self) -> None:
        wifi = self.ns("wifi")
        _ip("-n", wifi, "link", "add", WIFI_BRIDGE, "type", "bridge", "mcast_snooping", "0")
        stations = [(side, WIFI_PORTS[side], self.ns(side), WIFI_ADDRESSES[side], True) for side in PORTS]
        stations.append(("intruder", "wx", self.ns("intruder"), INTRUDER_IP, False))
        for _, port, ns, ip, isolated in stations:
            _ip("-n", wifi, "link", "add", port, "type", "veth", "peer", "name", WIFI_IFACE, "netns", ns)
            _ip("-n", wifi, "link", "set", port, "master", WIFI_BRIDGE)
            _ip("-n", wifi, "link", "set", port, "up")
            if isolated:  # the robots reach the access point (and hear the intruder), never each other
                _run(["bridge", "-n", wifi, "link", "set", "dev", port, "isolated", "on"])
            _ip("-n", ns, "addr", "add", f"{ip}/{PREFIX_LEN}", "dev", WIFI_IFACE)
            _ip("-n", ns, "link", "set", WIFI_IFACE, "up")
        _ip("-n", self.ns("intruder"), "route", "add", MCAST_ROUTE, "dev", WIFI_IFACE)
        _ip("-n", wifi, "addr", "add", f"{AP_IP}/{PREFIX_LEN}", "dev", WIFI_BRIDGE)
        _ip("-n", wifi, "link", "set", WIFI_BRIDGE, "up")

    def _netem(self) -> None:
        """netem on the Wi-Fi bridge's port towards each robot (everything it receives over the air)."""
        for port in WIFI_PORTS.values():
            _run(["tc", "-n", self.ns("wifi"), "qdisc", "add", "dev", port, "root"] + netem_args(self.link))

    def destroy(self) -> None:
        for name in self.names:
            _ip("netns", "del", name, check=False)
        self.created = False

    # -- what the launcher needs -----------------------------------------------------------
    def px4_addresses(self) -> tuple[str, str]:
        """(--px4-bind, --px4-remote) of the sim plant."""
        return f"0.0.0.0:{PX4_EMULATOR_PORT}", f"{QUADROTOR_IP}:{PX4_LINK_PORT}"

    def px4_link_args(self) -> list[str]:
        """px4_link's MAVLink endpoints in the quadrotor namespace."""
        return ["--autopilot", f"{HUB_IP}:{PX4_EMULATOR_PORT}", "--bind", f"0.0.0.0:{PX4_LINK_PORT}"]

    def a1_addresses(self) -> tuple[str, str]:
        """(--a1-bind, --a1-remote) of the sim plant's A1 emulator."""
        return f"0.0.0.0:{A1_EMULATOR_PORT}", f"{QUADRUPED_IP}:{UNITREE_LINK_PORT}"

    def unitree_link_args(self) -> list[str]:
        """unitree_link's endpoints in the quadruped namespace."""
        return ["--robot", f"{HUB_IP}:{A1_EMULATOR_PORT}", "--bind", f"0.0.0.0:{UNITREE_LINK_PORT}"]

    def link_args(self, side: str, key_file: str) -> list[str]:
        """The robot link's addresses in ``side``'s namespace: it sends to the access point."""
        return ["--bind", f"0.0.0.0:{LINK_PORT}", "--peer", f"{AP_IP}:{AP_PORTS[side]}", "--key-file", key_file,
                "--local-lcm-url", f"udpm://{LCM_GROUP}:{LCM_PORT}?ttl=0"]

    def wifi_argv(self, seed: int, faults: list[str]) -> list[str]:
        """The access point and intruder (:mod:`cabletow.launcher.wifi`), run in the Wi-Fi namespace."""
        import sys
        argv = [sys.executable, "-m", "cabletow.launcher.wifi", "--seed", str(seed), "--intruder", self.ns("intruder")]
        for side, port in AP_PORTS.items():
            to = "quadrotor" if side == "quadruped" else "quadruped"
            argv += ["--route", f"{side}_to_{to}={port}={WIFI_ADDRESSES[to]}:{LINK_PORT}"]
        if self.backend == "relay":
            argv += ["--impair", "--delay-ms", repr(self.link.delay_ms), "--jitter-ms", repr(self.link.jitter_ms),
                     "--loss", repr(self.link.loss)]
        for spec in faults:
            argv += ["--fault", spec]
        return argv

    def qdisc_show(self) -> str:
        return "\n".join(_run(["tc", "-n", self.ns("wifi"), "qdisc", "show", "dev", port], check=False).stdout
                         for port in WIFI_PORTS.values())
