"""The emulated Wi-Fi of ``sim --split``: the access point between the two robots' links, and
the intruder that the ``forge`` and ``replay`` faults put on it.

One process in the Wi-Fi namespace (:mod:`cabletow.launcher.split`). Each robot's link sends
its datagrams to the access point's port for the other robot; the access point forwards them
to the other robot's link after a delay drawn uniformly from [delay - jitter, delay + jitter],
or loses them with probability ``loss`` (``--impair``: the relay backend; with the netem
backend the kernel's netem on the Wi-Fi bridge does that and this process forwards unimpaired).
Per direction the link is FIFO. Decisions are a keyed hash of (seed, datagram), so a lockstep
run loses the same datagrams every time.

The intruder has its own namespace on the Wi-Fi, and no key. Its time is the newest stamp of
the link datagrams it overhears (the sim clock: it has no other):

* ``forge:CHANNEL@T1-T2``: every 50 ms, a well-formed message on CHANNEL (a trajectory shifted
  by 1.5 m, a wall of obstacles, a mission to stop and land, a parameter change that makes the
  quadrotor ignore the quadruped's trajectory)
  sent to the receiving link in a datagram with a plausible header (the real sender, the next
  sequence number, a fresh stamp) and a MAC made with another key; and the same message as LCM
  multicast onto the Wi-Fi, where no robot's bus listens.
* ``replay:CHANNEL@T1-T2``: every 20 ms, one authentic datagram on CHANNEL delivered earlier
  (alternately the newest and the oldest kept) sent again to the link it was meant for.

``python -m cabletow.launcher.wifi --route PORT=HOST:PORT ... [--impair --delay-ms D
--jitter-ms J --loss P] --seed N [--intruder NS] [--fault SPEC ...]`` prints ``wifi: ready``
once its sockets are up, and its counters as one JSON line on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import hashlib
import json
import os
import select
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass, field

from cabletow import channels, msgs
from cabletow.robot_link import datagram as D
from cabletow.robot_link.exchange import EXCHANGE, other
from cabletow.runtime import faults as F
from cabletow.runtime import wire

READY_LINE = "wifi: ready"
CLONE_NEWNET = 0x40000000
LCM_GROUP, LCM_PORT = "239.255.76.67", 7667
FORGE_PERIOD_US = 50_000
REPLAY_PERIOD_US = 20_000
CAPTURE = 2000
"""Authentic datagrams kept per channel for the replay fault [-]."""
_libc = ctypes.CDLL(None, use_errno=True)


def in_netns(name: str, fn):
    """Call ``fn()`` with this thread in the named network namespace, then come back."""
    own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    target = os.open(f"/run/netns/{name}", os.O_RDONLY)
    try:
        if _libc.setns(target, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f"setns {name}")
        try:
            return fn()
        finally:
            _libc.setns(own, CLONE_NEWNET)
    finally:
        os.close(own)
        os.close(target)


@dataclass
class Route:
    """One direction: datagrams arriving on ``sock`` go to ``dest``."""

    name: str
    sock: socket.socket
    dest: tuple[str, int]
    queue: collections.deque = field(default_factory=collections.deque)
    last_departure: float = 0.0
    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    bytes: int = 0
    delay_sum_s: float = 0.0
    by_channel: collections.Counter = field(default_factory=collections.Counter)

    def stats(self) -> dict:
        return {"datagrams": self.received, "forwarded": self.forwarded, "dropped": self.dropped,
                "bytes": self.bytes, "mean_delay_ms": 1e3 * self.delay_sum_s / max(self.forwarded, 1),
                "channels": dict(self.by_channel)}


def lcm_datagram(channel: str, payload: bytes, seqno: int) -> bytes:
    """One LCM small message (the udpm provider's format: magic, seqno, channel, NUL, data)."""
    return b"LC02" + struct.pack(">I", seqno) + channel.encode() + b"\0" + payload


def forged_message(channel: str, overheard: bytes | None, stamp_us: int, target_side: str) -> object | None:
    """A harmful but well-formed message on ``channel`` (``overheard``: the newest authentic one)."""
    cls = channels.type_of(channel)
    if cls is msgs.predicted_trajectory_t:
        m = wire.decode(overheard, cls) if overheard else None
        if m is None:
            m = cls()
            m.n, m.dt, m.robot = 10, 0.03, 0 if channel.startswith("QUADRUPED") else 1
            m.p, m.v = [[0.0, 0.0, 0.5]] * 10, [[0.0, 0.0, 0.0]] * 10
        m.p = [[p[0] + 1.5, p[1], p[2]] for p in m.p]   # where the other robot is headed
        m.utime = m.t0_utime = stamp_us
        return m
    if cls is msgs.param_request_t:
        m = cls()
        m.utime, m.action, m.value = stamp_us, 2, 0.0
        # stop the receiving robot's MPC from using its peer's trajectory at all
        m.process, m.name = ("quadrotor_mpc", "traj_max_age_s") if target_side == "quadrotor" else \
            ("quadruped_mpc", "position_gain_1_s")
        return m
    if cls is msgs.obstacle_list_t:
        m = cls()   # a wall of obstacles across the way
        m.utime, m.n = stamp_us, 5
        m.center, m.radius = [[2.0, -1.0 + 0.5 * k, 0.5] for k in range(5)], [0.5] * 5
        return m
    if cls is msgs.mission_goal_t:
        m = wire.decode(overheard, cls) if overheard else cls()
        m.utime, m.phase = stamp_us, 2   # stop and land
        return m
    return wire.decode(overheard, cls) if overheard else None


class Air:
    def __init__(self, routes: list[Route], delay_s: float, jitter_s: float, loss: float, impair: bool,
                 seed: int, faults: list[F.Fault], intruder: tuple[socket.socket, socket.socket] | None):
        self.routes = {r.sock.fileno(): r for r in routes}
        self.by_side = {r.name.split("_to_")[1]: r for r in routes}
        self.delay_s, self.jitter_s, self.loss, self.impair = delay_s, jitter_s, loss, impair
        self.key = str(seed).encode()
        self.faults = faults
        self.intruder = intruder
        self.intruder_key = hashlib.sha256(b"not the deployment key" + self.key).digest()
        self.now_us = 0
        self.last_seq: dict[int, int] = {}
        self.newest: dict[str, bytes] = {}
        self.captured: dict[str, collections.deque] = collections.defaultdict(lambda: collections.deque(maxlen=CAPTURE))
        self.next_attack: dict[str, int] = {}
        self.replay_turn = 0
        self.lcm_seqno = 0
        self.forged = collections.Counter()
        self.replayed = collections.Counter()
        self.stop = False

    def _decide(self, data: bytes) -> tuple[bool, float]:
        h = hashlib.blake2b(data, digest_size=16, key=self.key).digest()
        u1 = int.from_bytes(h[:8], "little") / 2.0**64
        u2 = int.from_bytes(h[8:], "little") / 2.0**64
        delay = self.delay_s + self.jitter_s * (2.0 * u2 - 1.0)
        return self.impair and u1 < self.loss, max(0.0, delay) if self.impair else 0.0

    def _receive(self, r: Route) -> None:
        while True:
            try:
                data, _ = r.sock.recvfrom(D.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            r.received += 1
            r.bytes += len(data)
            self._overhear(data, r)
            lost, delay = self._decide(data)
            if lost:
                r.dropped += 1
                continue
            now = time.monotonic()
            depart = max(r.last_departure, now + delay)
            r.last_departure = depart
            r.queue.append((depart, now, data))

    def _overhear(self, data: bytes, r: Route) -> None:
        try:
            d = D.parse(data)
        except ValueError:
            return
        self.now_us = max(self.now_us, d.stamp_us)
        self.last_seq[d.sender] = max(self.last_seq.get(d.sender, 0), d.seq)
        if d.channel:
            r.by_channel[d.channel] += 1
            self.newest[d.channel] = d.payload

    def _deliver(self) -> float:
        """Send what is due; seconds until the next departure (or 0.05)."""
        now = time.monotonic()
        wait = 0.05
        for r in self.routes.values():
            while r.queue and r.queue[0][0] <= now:
                _, received_at, data = r.queue.popleft()
                try:
                    r.sock.sendto(data, r.dest)
                    r.forwarded += 1
                    r.delay_sum_s += now - received_at
                except OSError:
                    r.dropped += 1
                    continue
                self._capture(data, r.dest)
            if r.queue:
                wait = min(wait, max(0.0, r.queue[0][0] - now))
        return wait

    def _capture(self, data: bytes, dest: tuple[str, int]) -> None:
        """Keep a delivered datagram for the replay fault (only delivered ones: a copy of one the
        Wi-Fi lost, or one overtaking its original, would be the original)."""
        if not any(f.kind == "replay" for f in self.faults):
            return
        try:
            channel = D.parse(data).channel
        except ValueError:
            return
        if channel:
            self.captured[channel].append((data, dest))

    # -- the intruder ------------------------------------------------------------------------
    def _attack(self) -> None:
        if self.intruder is None or not self.now_us:
            return
        t = self.now_us / 1e6
        for f in self.faults:
            if not f.active(t) or self.now_us < self.next_attack.get(f.spec, 0):
                continue
            if f.kind == "forge":
                self.next_attack[f.spec] = self.now_us + FORGE_PERIOD_US
                self._forge(f.target)
            elif f.kind == "replay":
                self.next_attack[f.spec] = self.now_us + REPLAY_PERIOD_US
                self._replay(f.target)

    def _forge(self, channel: str) -> None:
        unicast, multicast = self.intruder
        senders = [e.sender for e in EXCHANGE if e.channel == channel]
        sides = D.SIDES if not senders or senders[0] == "any" else (senders[0],)
        for sender in sides:
            target = other(sender)
            msg = forged_message(channel, self.newest.get(channel), self.now_us, target)
            if msg is None:
                continue
            payload = wire.encode(msg)
            s = D.SIDES.index(sender)
            seq = self.last_seq.get(s, self.now_us) + 1
            datagram = D.sign(self.intruder_key, D.Datagram(s, D.DATA, seq, self.now_us, 0, 0, channel, payload))
            try:
                unicast.sendto(datagram, self.by_side[target].dest)
                self.forged[f"{channel}.unicast"] += 1
                multicast.sendto(lcm_datagram(channel, payload, self.lcm_seqno), (LCM_GROUP, LCM_PORT))
                self.lcm_seqno += 1
                self.forged[f"{channel}.multicast"] += 1
            except OSError:
                self.forged[f"{channel}.send_errors"] += 1

    def _replay(self, channel: str) -> None:
        kept = self.captured.get(channel)
        if not kept:
            return
        data, dest = kept[-1] if self.replay_turn % 2 == 0 else kept[0]
        self.replay_turn += 1
        try:
            self.intruder[0].sendto(data, dest)
            self.replayed[channel] += 1
        except OSError:
            self.replayed[f"{channel}.send_errors"] += 1

    def run(self) -> None:
        fds = list(self.routes)
        while not self.stop:
            wait = self._deliver()
            try:
                ready, _, _ = select.select(fds, [], [], wait)
            except InterruptedError:
                continue
            for fd in ready:
                self._receive(self.routes[fd])
            self._attack()
        self._deliver()

    def stats(self) -> dict:
        return {"wifi": {r.name: r.stats() for r in self.routes.values()},
                "forged": dict(self.forged), "replayed": dict(self.replayed)}


def _intruder_sockets(ns: str) -> tuple[socket.socket, socket.socket]:
    def make() -> tuple[socket.socket, socket.socket]:
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.bind(("0.0.0.0", 0))
        m = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        m.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        return u, m
    return in_netns(ns, make)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cabletow.launcher.wifi")
    ap.add_argument("--route", action="append", required=True, metavar="NAME=PORT=HOST:PORT",
                    help="e.g. quadruped_to_quadrotor=17610=10.214.0.3:17600")
    ap.add_argument("--impair", action="store_true", help="apply delay, jitter and loss here (relay backend)")
    ap.add_argument("--delay-ms", type=float, default=0.0)
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--intruder", default=None, help="the intruder's network namespace")
    ap.add_argument("--fault", action="append", default=[])
    args = ap.parse_args(argv)
    routes = []
    for spec in args.route:
        name, port, dest = spec.split("=")
        host, _, dport = dest.rpartition(":")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sock.bind(("0.0.0.0", int(port)))
        sock.setblocking(False)
        routes.append(Route(name, sock, (host, int(dport))))
    faults = [F.parse(s) for s in args.fault]
    intruder = _intruder_sockets(args.intruder) if args.intruder else None
    air = Air(routes, args.delay_ms / 1e3, args.jitter_ms / 1e3, args.loss, args.impair, args.seed, faults, intruder)

    def stop(signum, frame):  # noqa: ARG001
        air.stop = True
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(READY_LINE, flush=True)
    air.run()
    print(json.dumps(air.stats()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
