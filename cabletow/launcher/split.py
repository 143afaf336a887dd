"""``sim --split``: each robot's processes in its own network namespace, joined by Wi-Fi.

Topology (three named namespaces, unique per launcher pid, created by root with iproute2)::

        ctw<pid>-quadruped            ctw<pid>-plant                 ctw<pid>-quadrotor
      [ quadruped_* nodes ]   [ sim_plant, recorder, launcher ]   [ quadrotor_*, px4_link ]
        eth0 10.213.0.2  ---- qp ==== br0 10.213.0.1 ==== qr ----  eth0 10.213.0.3
                                  (Linux bridge, IGMP snooping off)

* Wired (the robots' own hardware, i.e. the plant): every namespace reaches the plant's bridge
  undegraded; LCM multicast (``ttl=1``, route 224.0.0.0/4 on each namespace's interface) and
  MAVLink (px4_link <-> the plant's PX4 emulator, unicast 10.213.0.3:14540 <-> 10.213.0.1:14580)
  cross it directly. Processes in one namespace still hear each other (multicast loopback).
* Wi-Fi (robot <-> robot only), one of two backends:

  - ``netem`` (kernel): the bridge ports towards each robot get an HTB root whose class 1:2 has
    a ``netem delay D J loss P`` leaf; a u32 filter sends only packets whose source is the
    *other* robot's address into it, so plant traffic on the same port is not degraded.
  - ``relay`` (user space, :mod:`cabletow.launcher.relay`; used when the kernel lacks netem,
    ``CONFIG_NET_SCH_NETEM``): the two robot ports are isolated on the bridge (``bridge link set
    isolated on``: they reach the plant but never each other) and a relay process with one
    multicast socket in each robot namespace forwards what one robot's processes publish to the
    other with the delay, jitter and loss (FIFO per direction, decisions seeded by ``--seed``),
    re-sent with ttl=0 so it stays in the destination namespace.

Cleanup: :meth:`Topology.destroy` deletes the namespaces (veths and bridge go with them); the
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
_NAME_RE = re.compile(r"^ctw(\d+)-(plant|quadruped|quadrotor|probe)$")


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
        return [self.hub, self.ns("quadruped"), self.ns("quadrotor")]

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
            "namespaces": json.dumps({"plant": self.hub, "quadruped": self.ns("quadruped"),
                                      "quadrotor": self.ns("quadrotor")}),
            "addresses": json.dumps(ADDRESSES),
            "scope": "robot<->robot only (plant<->robot traffic not degraded)",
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
            if self.backend == "relay":
                _run(["bridge", "-n", hub, "link", "set", "dev", port, "isolated", "on"])
            _ip("-n", robot, "addr", "add", f"{ADDRESSES[side]}/{PREFIX_LEN}", "dev", ROBOT_IFACE)
            _ip("-n", robot, "link", "set", ROBOT_IFACE, "up")
            _ip("-n", robot, "route", "add", MCAST_ROUTE, "dev", ROBOT_IFACE)
        _ip("-n", hub, "addr", "add", f"{HUB_IP}/{PREFIX_LEN}", "dev", BRIDGE)
        _ip("-n", hub, "link", "set", BRIDGE, "up")
        _ip("-n", hub, "route", "add", MCAST_ROUTE, "dev", BRIDGE)
        if self.backend == "netem":
            self._netem()

    def _netem(self) -> None:
        """netem on each robot-facing bridge port, for packets from the other robot only."""
        hub = self.hub
        for side, port in PORTS.items():
            other = "quadrotor" if side == "quadruped" else "quadruped"
            tc = ["tc", "-n", hub]
            _run(tc + ["qdisc", "add", "dev", port, "root", "handle", "1:", "htb", "default", "1"])
            for cid in ("1:1", "1:2"):
                _run(tc + ["class", "add", "dev", port, "parent", "1:", "classid", cid, "htb", "rate", "10gbit"])
            _run(tc + ["qdisc", "add", "dev", port, "parent", "1:2", "handle", "20:"] + netem_args(self.link))
            _run(tc + ["filter", "add", "dev", port, "parent", "1:", "protocol", "ip", "prio", "1", "u32",
                       "match", "ip", "src", f"{ADDRESSES[other]}/32", "flowid", "1:2"])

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

    def relay_argv(self, seed: int) -> list[str]:
        import sys
        return [sys.executable, "-m", "cabletow.launcher.relay",
                "--a", f"{self.ns('quadruped')}={QUADRUPED_IP}", "--b", f"{self.ns('quadrotor')}={QUADROTOR_IP}",
                "--group", f"{LCM_GROUP}:{LCM_PORT}", "--delay-ms", repr(self.link.delay_ms),
                "--jitter-ms", repr(self.link.jitter_ms), "--loss", repr(self.link.loss), "--seed", str(seed)]

    def qdisc_show(self) -> str:
        return "\n".join(_run(["tc", "-n", self.hub, "qdisc", "show", "dev", port], check=False).stdout
                         for port in PORTS.values())
