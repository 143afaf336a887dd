"""The robot link's datagram: layout, HMAC-SHA256 signature, and the checks a receiver applies.

One UDP datagram carries one LCM message of an exchange channel (or a heartbeat), signed with the
deployment's shared key. Layout (network byte order)::

    magic    4s   b"CTL1"
    sender   B    0 = quadruped, 1 = quadrotor (the link that signed it)
    kind     B    0 = data, 1 = heartbeat
    seq      Q    the sender's counter: strictly increasing, also across restarts (it starts at
                  the sender's clock in µs when its link starts)
    stamp    q    the sender's clock when it sent the datagram [µs]
    echo     q    the newest stamp the sender has received from us (0 = none yet) [µs]
    hold     I    how long the sender held that echo before sending [µs]
    chlen    B    length of the channel name
    channel  chlen bytes, ASCII ('' for a heartbeat)
    payload  the LCM-encoded message (empty for a heartbeat)
    mac      32s  HMAC-SHA256(key, every byte before it)

The receiver's checks, in order, each with its reject reason (``link.rejected.<reason>``):
``malformed`` (too short, wrong magic, lengths that do not add up, a sender that is not the
peer), ``forged`` (the MAC does not verify: no key, a wrong key, or altered bytes), ``replayed``
(a seq already seen, or older than the replay window), ``stale`` (a stamp further than the
allowed clock skew from the receiver's clock, or from before the receiver started). The window
and the freshness bound are only updated by datagrams whose MAC verified, so a forger cannot
move them.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
from dataclasses import dataclass

MAGIC = b"CTL1"
HEADER = struct.Struct(">4sBBQqqIB")
MAC_LEN = hashlib.sha256().digest_size
MAX_DATAGRAM = 65_507
"""Largest UDP payload over IPv4 [bytes]."""
KEY_MIN_BYTES = 32
"""Shortest key accepted [bytes] (HMAC-SHA256's block of security)."""
SIDES = ("quadruped", "quadrotor")
DATA, HEARTBEAT = 0, 1


class Reject(enum.Enum):
    """Why a received datagram was dropped (``link.rejected.<value>``)."""

    MALFORMED = "malformed"
    FORGED = "forged"
    REPLAYED = "replayed"
    STALE = "stale"


@dataclass(frozen=True)
class Datagram:
    sender: int
    kind: int
    seq: int
    stamp_us: int
    echo_us: int
    hold_us: int
    channel: str
    payload: bytes


def sign(key: bytes, d: Datagram) -> bytes:
    """The datagram's bytes, MAC included."""
    name = d.channel.encode("ascii")
    body = HEADER.pack(MAGIC, d.sender, d.kind, d.seq, d.stamp_us, d.echo_us, d.hold_us, len(name)) + name + d.payload
    return body + hmac.new(key, body, hashlib.sha256).digest()


def parse(data: bytes) -> Datagram:
    """The fields of a datagram (MAC not checked); ValueError if it is not one."""
    if len(data) < HEADER.size + MAC_LEN:
        raise ValueError(f"{len(data)} bytes: shorter than a header and a MAC")
    magic, sender, kind, seq, stamp, echo, hold, chlen = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ValueError(f"magic {magic!r} is not {MAGIC!r}")
    if sender >= len(SIDES) or kind not in (DATA, HEARTBEAT):
        raise ValueError(f"sender {sender} / kind {kind} out of range")
    start = HEADER.size + chlen
    if start > len(data) - MAC_LEN:
        raise ValueError(f"channel length {chlen} runs into the MAC")
    try:
        channel = data[HEADER.size:start].decode("ascii")
    except UnicodeDecodeError:
        raise ValueError("channel name is not ASCII") from None
    if (kind == DATA) != bool(channel):
        raise ValueError("a data datagram names a channel, a heartbeat none")
    return Datagram(sender, kind, seq, stamp, echo, hold, channel, bytes(data[start:len(data) - MAC_LEN]))


def mac_ok(key: bytes, data: bytes) -> bool:
    expected = hmac.new(key, data[:-MAC_LEN], hashlib.sha256).digest()
    return hmac.compare_digest(expected, data[-MAC_LEN:])


class ReplayWindow:
    """Sliding window of the last ``size`` sequence numbers accepted from one sender (the
    anti-replay window of IPsec, RFC 4303 §3.4.3): a seq above the top slides it; one inside
    is accepted once; one below it is refused."""

    def __init__(self, size: int = 1024):
        self.size = size
        self.top = -1
        self.bits = 0
        """Bit i set: seq ``top - i`` was accepted."""

    def check(self, seq: int) -> bool:
        """Whether ``seq`` would be accepted (nothing changes)."""
        if seq > self.top:
            return True
        offset = self.top - seq
        return offset < self.size and not (self.bits >> offset) & 1

    def accept(self, seq: int) -> None:
        if seq > self.top:
            shift = seq - self.top
            self.bits = ((self.bits << shift) | 1) & ((1 << self.size) - 1) if shift < self.size else 1
            self.top = seq
        else:
            self.bits |= 1 << (self.top - seq)


class Receiver:
    """Verifies the peer's datagrams: :meth:`check` returns the datagram or a reject reason.

    peer: the index in :data:`SIDES` of the one sender accepted.
    max_skew_us: the largest |stamp - own clock| accepted [µs].
    started_us: own clock when this link started: older stamps are stale, so a datagram
        recorded before a restart of this receiver (whose window starts empty) is refused. No
        skew is allowed here: a peer clock behind ours only delays the first datagrams taken.
    """

    def __init__(self, key: bytes, peer: int, max_skew_us: int, started_us: int, window: int = 1024):
        self.key, self.peer, self.max_skew_us, self.started_us = key, peer, max_skew_us, started_us
        self.window = ReplayWindow(window)

    def check(self, data: bytes, now_us: int) -> Datagram | Reject:
        try:
            d = parse(data)
        except ValueError:
            return Reject.MALFORMED
        if d.sender != self.peer:
            return Reject.MALFORMED
        if not mac_ok(self.key, data):
            return Reject.FORGED
        if not self.window.check(d.seq):
            return Reject.REPLAYED
        if abs(d.stamp_us - now_us) > self.max_skew_us or d.stamp_us < self.started_us:
            return Reject.STALE
        self.window.accept(d.seq)
        return d
