"""quadruped_link / quadrotor_link: one robot's end of the robot-to-robot link (one per computer).

Each robot's LCM bus stays on its own computer. This node forwards the exchange channels its
robot sends (:mod:`cabletow.robot_link.exchange`) to the peer, one signed datagram per message
(:mod:`cabletow.robot_link.datagram`), and republishes on its own bus what the peer's link sent.

* In: the local exchange channels (every message, ``history``), and ``ROBOT_LINK_RX_<SIDE>``:
  the datagrams the shell (:mod:`cabletow.shells.robot_link`) read from the UDP socket.
* Out: ``ROBOT_LINK_TX_<SIDE>`` (the shell sends each datagram to the peer), the peer's
  messages on their own channels (the shell puts them on the local bus only), FAULT_EVENT.
* Nothing is sent to a peer that has not yet proven it holds the key (a valid datagram heard):
  with a wrong key on one computer nothing crosses, and the link says why. Until then, and
  whenever the peer is silent, heartbeats go out every ``hello_period_s``.
* Health: a peer silent for ``peer_timeout_s`` is a FAULT_EVENT (``detected``); when it is heard
  again, ``recovered``. Meanwhile the MPCs see their peer's trajectory age and fall back as
  they do without one. Round-trip time comes from each datagram's echo of the peer's stamp.
* Loops: a message this node put on its bus is never sent back, and a peer message already on
  the bus (the sim plant's MISSION_GOAL heard by both robots) is not put there twice.
* Time: on a robot each computer steps on its own monotonic clock. Stamps on the link, and the
  times inside the messages it carries (``utime``, ``t0_utime``), are on the clock the two
  computers share (realtime, kept in step by chrony/NTP): shifted on the way out and back on
  the way in. In simulation both run on the sim clock and nothing is shifted.
"""

from __future__ import annotations

import collections
import hashlib

from cabletow import channels, msgs
from cabletow.codec import pack_datagrams, split_datagrams
from cabletow.nodes.events import FAULT_EVENT
from cabletow.params import UNITLESS, param, parameters
from cabletow.robot_link import datagram as D
from cabletow.robot_link.exchange import Exchange, other, received_by, sent_by
from cabletow.runtime import wire
from cabletow.runtime.node import Inbox, Input, Node, Outputs, to_utime

RX_PREFIX, TX_PREFIX = "ROBOT_LINK_RX_", "ROBOT_LINK_TX_"
EVENT_QUEUE = 256
"""Event messages (no rate limit) held for the peer at most [messages]; older ones are dropped."""
DIGESTS = 1024
"""Recent messages remembered by digest, per direction, to break loops [messages]."""
NEW_SESSION_SEQ_JUMP = 10_000
"""A peer seq this far above the last one: the peer's link restarted (loss counting restarts)."""


@parameters
class RobotLinkParams:
    side: str = param("quadruped", UNITLESS, choices=D.SIDES)
    """The robot this link runs on."""
    period_s: float = param(0.01, "s", (0.001, 0.1))
    """Step period: forwarding latency is at most one step."""
    max_skew_s: float = param(0.5, "s", (0.01, 10.0))
    """Largest |peer stamp - own clock| accepted (the two computers' clock offset plus the link's
    delay)."""
    replay_window: int = param(1024, UNITLESS, (64, 65536))
    """Sequence numbers remembered per peer (a late datagram older than this is refused)."""
    heartbeat_period_s: float = param(0.25, "s", (0.05, 10.0))
    """A heartbeat when nothing else went to the peer for this long."""
    hello_period_s: float = param(0.1, "s", (0.01, 10.0))
    """Heartbeat period while the peer is not heard (at start and while it is silent)."""
    peer_timeout_s: float = param(1.0, "s", (0.05, 60.0))
    """Peer silent this long: a FAULT_EVENT."""
    extra_channels: str = param("", UNITLESS)
    """Channels exchanged besides the table, comma-separated, both ways (test fixtures)."""


@parameters
class QuadrupedLinkParams(RobotLinkParams):
    side: str = param("quadruped", UNITLESS, choices=D.SIDES)


@parameters
class QuadrotorLinkParams(RobotLinkParams):
    side: str = param("quadrotor", UNITLESS, choices=D.SIDES)


def _digest(data: bytes) -> bytes:
    return hashlib.blake2b(data, digest_size=16).digest()


class _Recent:
    """A bounded set of recent digests."""

    def __init__(self, size: int = DIGESTS):
        self.order: collections.deque[bytes] = collections.deque(maxlen=size)
        self.members: set[bytes] = set()

    def add(self, d: bytes) -> None:
        if d in self.members:
            return
        if len(self.order) == self.order.maxlen:
            self.members.discard(self.order[0])
        self.order.append(d)
        self.members.add(d)

    def __contains__(self, d: bytes) -> bool:
        return d in self.members


class RobotLinkNode(Node):
    outputs = ()
    """Class level: nothing another process waits on (the instance lists what it publishes)."""
    replayable = False
    """Not from a log: the key is in no log, and the peer's datagrams are not recorded."""

    def __init__(self, params: RobotLinkParams = QuadrupedLinkParams()):
        super().__init__()
        self.params = params
        self.side, self.peer_side = params.side, other(params.side)
        self.name = f"{self.side}_link"
        self.period_s = params.period_s
        extra = tuple(Exchange(c.strip(), "any", None, "extra") for c in params.extra_channels.split(",") if c.strip())
        self.sends = {e.channel: e for e in sent_by(self.side) + extra}
        self.accepts = {e.channel for e in received_by(self.side) + extra}
        self.rx_channel, self.tx_channel = RX_PREFIX + self.side.upper(), TX_PREFIX + self.side.upper()
        self.inputs = tuple(Input(c, 1.0, history=True) for c in self.sends) + (Input(self.rx_channel, 1.0, history=True),)
        self.outputs = (self.tx_channel, FAULT_EVENT, *sorted(self.accepts))
        self.passthrough = tuple(sorted(self.accepts))
        self.key: bytes | None = None
        self.receiver: D.Receiver | None = None
        self.next_seq = 0
        self.clock_offset_us = 0
        self.warnings: list[str] = []
        """Lines for the process log (the shell prints and clears them)."""
        self.pending: dict[str, collections.deque] = {
            c: collections.deque(maxlen=1 if e.max_rate_hz else EVENT_QUEUE) for c, e in self.sends.items()}
        self.last_sent_us: dict[str, int] = {}
        self.put_on_bus, self.heard_on_bus = _Recent(), _Recent()
        self.counts = collections.Counter()
        self.peer_authenticated = False
        self.peer_up = False
        self.last_heard_us: int | None = None
        self.peer_stamp_us = 0
        self.peer_stamp_heard_us = 0
        self.last_tx_us = -(1 << 62)
        self.rtt_ms: float | None = None
        self.now_us = 0
        self.session_first_seq: int | None = None
        self.session_last_seq = -1
        self.session_received = 0

    def attach(self, key: bytes, first_seq: int, clock_offset_us: int = 0) -> None:
        """What the shell provides: the deployment key, this start's first sequence number (the
        clock in µs, so it grows across restarts) and the offset from the step clock to the
        clock both computers share (realtime on the robots, 0 on the sim clock)."""
        if len(key) < D.KEY_MIN_BYTES:
            raise ValueError(f"link key is {len(key)} bytes, at least {D.KEY_MIN_BYTES} needed")
        self.key, self.next_seq, self.clock_offset_us = key, first_seq, clock_offset_us

    # -- the step ----------------------------------------------------------------------------
    def step(self, t: float, inbox: Inbox) -> Outputs:
        if self.key is None:
            raise RuntimeError("no key attached (the shell calls attach() before the first step)")
        now = to_utime(t) + self.clock_offset_us
        self.now_us = now
        if self.receiver is None:
            self.receiver = D.Receiver(self.key, D.SIDES.index(self.peer_side), to_utime(self.params.max_skew_s),
                                       started_us=now, window=self.params.replay_window)
        out: dict[str, list] = collections.defaultdict(list)
        for batch in inbox.all(self.rx_channel):
            for data in split_datagrams(batch):
                self._receive(data, now, out)
        for channel in self.sends:
            for msg in inbox.all(channel):
                self._queue(channel, msg)
        self._health(now, out)
        tx = self._transmit(now)
        if tx:
            out[self.tx_channel] = [pack_datagrams(tx)]
        return dict(out)

    def _receive(self, data: bytes, now: int, out: dict) -> None:
        assert self.receiver is not None
        result = self.receiver.check(data, now)
        if isinstance(result, D.Reject):
            self._reject(result, data)
            return
        if result.kind == D.DATA and result.channel not in self.accepts:
            self._reject(D.Reject.MALFORMED, data)  # signed by the peer, but not a channel it may send
            return
        msg = None
        if result.kind == D.DATA:
            try:
                msg = wire.decode(result.payload, channels.type_of(result.channel))
            except (wire.DecodeError, KeyError):
                self._reject(D.Reject.MALFORMED, data)
                return
        self._heard(result, now, out)
        self.counts["rx_datagrams"] += 1
        self.counts["rx_bytes"] += len(data)
        if msg is not None:
            local = result.payload
            if self.clock_offset_us:
                shift_times(msg, -self.clock_offset_us)
                local = wire.encode(msg)
            digest = _digest(local)
            if digest in self.heard_on_bus:
                self.counts["already_on_bus"] += 1
                return
            self.put_on_bus.add(digest)
            out[result.channel].append(msg)
            self.counts["republished"] += 1

    def _reject(self, reason: D.Reject, data: bytes) -> None:
        self.counts[f"rejected_{reason.value}"] += 1
        if reason is D.Reject.FORGED and not self.peer_authenticated and self.counts["rejected_forged"] == 3:
            self.warnings.append(
                f"{self.name}: datagrams signed as {self.peer_side}_link fail authentication and none has "
                "verified yet: the two computers hold different link keys (or someone without the key is "
                "sending). Nothing is forwarded until the peer's datagrams verify; install the same key on "
                "both (deploy/README.md).")

    def _heard(self, d: D.Datagram, now: int, out: dict) -> None:
        if not self.peer_authenticated:
            self.warnings.append(f"{self.name}: {self.peer_side}_link authenticated; forwarding")
        if self.peer_authenticated and not self.peer_up:
            silent = (now - (self.last_heard_us or now)) / 1e6
            out[FAULT_EVENT].append(self._event(now, "recovered", f"{self.peer_side}_link heard again after {silent:.2f} s"))
        self.peer_authenticated = self.peer_up = True
        self.last_heard_us = now
        self.peer_stamp_us, self.peer_stamp_heard_us = d.stamp_us, now
        if d.echo_us:
            rtt_us = now - d.echo_us - d.hold_us
            if 0 <= rtt_us < 10_000_000:
                self.rtt_ms = rtt_us / 1e3
        if self.session_first_seq is None or d.seq > self.session_last_seq + NEW_SESSION_SEQ_JUMP:
            self.session_first_seq, self.session_received = d.seq, 0
        self.session_last_seq = max(self.session_last_seq, d.seq)
        self.session_received += 1

    def _queue(self, channel: str, msg: object) -> None:
        payload = wire.encode(msg)
        digest = _digest(payload)
        if digest in self.put_on_bus:
            return  # our own republication of the peer's message: never sent back
        self.heard_on_bus.add(digest)
        if self.clock_offset_us:
            shared = wire.decode(payload, type(msg))
            shift_times(shared, self.clock_offset_us)
            payload = wire.encode(shared)
        q = self.pending[channel]
        if len(q) == q.maxlen and self.sends[channel].max_rate_hz is None:
            self.counts["dropped_queue_full"] += 1
        elif len(q) == q.maxlen:
            self.counts["superseded"] += 1
        q.append(payload)

    def _health(self, now: int, out: dict) -> None:
        if self.peer_up and self.last_heard_us is not None and \
                now - self.last_heard_us > to_utime(self.params.peer_timeout_s):
            self.peer_up = False
            self.counts["peer_timeouts"] += 1
            out[FAULT_EVENT].append(self._event(
                now, "detected", f"{self.peer_side}_link silent for {self.params.peer_timeout_s:g} s; the MPCs "
                "fall back as without the other robot's trajectory"))

    def _transmit(self, now: int) -> list[bytes]:
        tx = []
        if self.peer_authenticated:
            for channel, e in self.sends.items():
                q = self.pending[channel]
                if e.max_rate_hz and q and now - self.last_sent_us.get(channel, -(1 << 62)) < 1e6 / e.max_rate_hz - 1:
                    continue
                if q:
                    self.last_sent_us[channel] = now
                while q:
                    tx.append(self._sign(D.DATA, channel, q.popleft(), now))
        quiet_s = self.params.heartbeat_period_s if self.peer_up else self.params.hello_period_s
        if not tx and now - self.last_tx_us >= to_utime(quiet_s):
            tx.append(self._sign(D.HEARTBEAT, "", b"", now))
        if tx:
            self.last_tx_us = now
            self.counts["tx_datagrams"] += len(tx)
            self.counts["tx_bytes"] += sum(len(x) for x in tx)
        return tx

    def _sign(self, kind: int, channel: str, payload: bytes, now: int) -> bytes:
        assert self.key is not None
        echo = self.peer_stamp_us
        hold = max(0, min(now - self.peer_stamp_heard_us, 0xFFFFFFFF)) if echo else 0
        d = D.Datagram(D.SIDES.index(self.side), kind, self.next_seq, now, echo, hold, channel, payload)
        self.next_seq += 1
        return D.sign(self.key, d)

    def _event(self, now: int, kind: str, detail: str) -> msgs.fault_event_t:
        m = msgs.fault_event_t()
        m.utime = now - self.clock_offset_us
        m.kind, m.process, m.detail, m.spec = kind, self.name, detail, ""
        return m

    def safe_output(self, t: float, reason: str) -> Outputs:
        return {}  # a link that cannot step forwards nothing: each MPC falls back on its own

    # -- status --------------------------------------------------------------------------------
    def loss(self) -> float | None:
        if self.session_first_seq is None:
            return None
        span = self.session_last_seq - self.session_first_seq + 1
        return max(0.0, 1.0 - self.session_received / span)

    def status_values(self) -> dict[str, float]:
        c = self.counts
        v = {k: float(c[k]) for k in ("tx_datagrams", "tx_bytes", "rx_datagrams", "rx_bytes", "republished",
                                      "superseded", "dropped_queue_full", "peer_timeouts")}
        v.update({f"rejected_{r.value}": float(c[f"rejected_{r.value}"]) for r in D.Reject})
        v["peer_up"] = float(self.peer_up)
        v["peer_authenticated"] = float(self.peer_authenticated)
        if self.rtt_ms is not None:
            v["rtt_ms"] = self.rtt_ms
        if self.last_heard_us is not None:
            v["last_heard_s"] = (self.now_us - self.last_heard_us) / 1e6
        loss = self.loss()
        if loss is not None:
            v["loss"] = loss
        return v


TIME_FIELDS = ("utime", "t0_utime")
"""Fields of the exchanged messages that hold a time of the producing computer [µs]."""


def shift_times(msg: object, offset_us: int) -> None:
    """Move ``msg``'s times by ``offset_us``: each computer's step clock (monotonic on a robot) to
    the clock both share (realtime) when sent, and back to the receiver's when received."""
    for name in TIME_FIELDS:
        if getattr(msg, name, 0):
            setattr(msg, name, int(getattr(msg, name)) + offset_us)
