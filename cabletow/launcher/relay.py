"""The user-space Wi-Fi link of ``sim --split`` (when the kernel has no netem).

One process, one multicast socket pair in each robot's network namespace (entered with
``setns`` while the sockets are created). Every LCM datagram that a process *in* namespace A
publishes (source address = A's interface address, and not our own re-send) is forwarded to
namespace B after a delay drawn uniformly from [delay - jitter, delay + jitter], or lost with
probability ``loss``; and the same from B to A. Per direction the link is FIFO (a datagram
never overtakes an earlier one: LCM fragments of one message stay in order). Decisions are a
hash of (seed, payload), so a lockstep run loses the same datagrams every time. Re-sends use
ttl=0 and multicast loopback, so they reach only B's local subscribers, never the plant's
bridge again. Datagrams from the plant (the wired side) are ignored: the kernel carries those.

``python -m cabletow.launcher.relay --a NS=IP --b NS=IP --group G:PORT --delay-ms D
--jitter-ms J --loss P --seed N`` prints ``link: ready`` once its sockets are set up, and its
counters as one JSON line on SIGINT/SIGTERM.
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

READY_LINE = "link: ready"
CLONE_NEWNET = 0x40000000
_libc = ctypes.CDLL(None, use_errno=True)


def setns(fd: int) -> None:
    if _libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def in_netns(name: str, fn):
    """Call ``fn()`` with this thread in the named network namespace, then come back."""
    own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    target = os.open(f"/run/netns/{name}", os.O_RDONLY)
    try:
        setns(target)
        try:
            return fn()
        finally:
            setns(own)
    finally:
        os.close(own)
        os.close(target)


def channel_of(data: bytes) -> str:
    """The LCM channel of a udpm datagram ('' for a non-first fragment or garbage)."""
    if len(data) < 8:
        return ""
    magic = data[:4]
    if magic == b"LC02":
        start = 8
    elif magic == b"LC03" and len(data) >= 20 and struct.unpack(">H", data[16:18])[0] == 0:
        start = 20
    else:
        return ""
    end = data.find(b"\0", start, start + 256)
    return data[start:end].decode(errors="replace") if end > 0 else ""


@dataclass
class Side:
    name: str
    ip: str
    recv: socket.socket
    send: socket.socket
    send_addr: tuple[str, int]


@dataclass
class Direction:
    src: Side
    dst: Side
    queue: collections.deque = field(default_factory=collections.deque)
    last_departure: float = 0.0
    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    bytes: int = 0
    by_channel: collections.Counter = field(default_factory=collections.Counter)
    dropped_by_channel: collections.Counter = field(default_factory=collections.Counter)
    delay_sum_s: float = 0.0

    def stats(self) -> dict:
        return {"received": self.received, "forwarded": self.forwarded, "dropped": self.dropped,
                "bytes": self.bytes, "mean_delay_ms": 1e3 * self.delay_sum_s / max(self.forwarded, 1),
                "channels": dict(self.by_channel), "dropped_channels": dict(self.dropped_by_channel)}


def open_side(ns: str, ip: str, group: str, port: int) -> Side:
    def make() -> tuple[socket.socket, socket.socket]:
        r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        r.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        r.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        r.bind(("0.0.0.0", port))
        mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton(ip))
        r.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        r.setblocking(False)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        s.bind((ip, 0))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(ip))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 * 1024 * 1024)
        return r, s
    recv, send = in_netns(ns, make)
    return Side(ns, ip, recv, send, send.getsockname())


class Link:
    def __init__(self, a: Side, b: Side, group: tuple[str, int], delay_s: float, jitter_s: float,
                 loss: float, seed: int):
        self.group = group
        self.delay_s, self.jitter_s, self.loss = delay_s, jitter_s, loss
        self.key = str(seed).encode()
        self.dirs = {a.recv.fileno(): Direction(a, b), b.recv.fileno(): Direction(b, a)}
        self.stop = False

    def _decide(self, data: bytes) -> tuple[bool, float]:
        h = hashlib.blake2b(data, digest_size=16, key=self.key).digest()
        u1 = int.from_bytes(h[:8], "little") / 2.0**64
        u2 = int.from_bytes(h[8:], "little") / 2.0**64
        delay = self.delay_s + self.jitter_s * (2.0 * u2 - 1.0)
        return u1 < self.loss, max(0.0, delay)

    def _receive(self, d: Direction) -> None:
        while True:
            try:
                data, addr = d.src.recv.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if addr[0] != d.src.ip or addr == d.src.send_addr:
                continue  # from the plant (wired) or our own re-send from the other side
            d.received += 1
            lost, delay = self._decide(data)
            ch = channel_of(data)
            if lost:
                d.dropped += 1
                if ch:
                    d.dropped_by_channel[ch] += 1
                continue
            now = time.monotonic()
            depart = max(d.last_departure, now + delay)
            d.last_departure = depart
            d.queue.append((depart, data, ch, now))

    def _send_due(self, now: float) -> float | None:
        """Send what is due; return the next departure time (None: queues empty)."""
        nxt = None
        for d in self.dirs.values():
            while d.queue and d.queue[0][0] <= now:
                _, data, ch, t_in = d.queue.popleft()
                try:
                    d.dst.send.sendto(data, self.group)
                except OSError:
                    d.dropped += 1
                    continue
                d.forwarded += 1
                d.bytes += len(data)
                d.delay_sum_s += time.monotonic() - t_in
                if ch:
                    d.by_channel[ch] += 1
            if d.queue:
                nxt = d.queue[0][0] if nxt is None else min(nxt, d.queue[0][0])
        return nxt

    def run(self) -> None:
        fds = list(self.dirs)
        nxt = None
        while not self.stop:
            timeout = 0.2 if nxt is None else max(0.0, nxt - time.monotonic())
            try:
                readable, _, _ = select.select(fds, [], [], timeout)
            except InterruptedError:
                readable = []
            for fd in readable:
                self._receive(self.dirs[fd])
            nxt = self._send_due(time.monotonic())

    def stats(self) -> dict:
        out = {}
        for d in self.dirs.values():
            out[f"{label(d.src.name)}_to_{label(d.dst.name)}"] = d.stats()
        return out


def label(ns: str) -> str:
    """``ctw123-quadrotor`` -> ``quadrotor``."""
    return ns.rsplit("-", 1)[-1]


def _ns_ip(text: str) -> tuple[str, str]:
    ns, sep, ip = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NS=IP, got {text!r}")
    return ns, ip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cabletow.launcher.relay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", type=_ns_ip, required=True, metavar="NS=IP")
    ap.add_argument("--b", type=_ns_ip, required=True, metavar="NS=IP")
    ap.add_argument("--group", default="239.255.76.67:7667", metavar="GROUP:PORT")
    ap.add_argument("--delay-ms", type=float, default=5.0)
    ap.add_argument("--jitter-ms", type=float, default=2.0)
    ap.add_argument("--loss", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    group, _, port = args.group.rpartition(":")
    a = open_side(*args.a, group, int(port))
    b = open_side(*args.b, group, int(port))
    link = Link(a, b, (group, int(port)), args.delay_ms / 1e3, args.jitter_ms / 1e3, args.loss, args.seed)

    def _stop(signum, frame):  # noqa: ARG001
        link.stop = True
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(READY_LINE, flush=True)
    link.run()
    print(json.dumps({"link": link.stats(), "delay_ms": args.delay_ms, "jitter_ms": args.jitter_ms,
                      "loss": args.loss}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
