"""px4_link as a process: the MAVLink socket to the autopilot, and the node over LCM.

Around each step of :class:`~cabletow.nodes.px4_link.Px4LinkNode` the shell hands the node the
frames the socket read (``PX4_MAVLINK_RX``, an ordinary inbox input) and sends the frames it
produced (``PX4_MAVLINK_TX``, one datagram per frame); both channels are also published, for
the log, so ``cabletow replay`` re-runs px4_link like any node. The node parses the frames
(and counts the bad ones); the shell only reads headers.

Lockstep (sim clock): ``pre_step`` first waits, bounded by ``--telemetry-timeout`` of wall
time, until the autopilot's telemetry stamped with this tick is in (ATTITUDE_QUATERNION and
LOCAL_POSITION_NED; the sim plant's emulator sends them when it polls at the start of each
tick). It waits only while that telemetry has been arriving at the previous tick, so a silent
link costs one time-out, not one per tick.

Clock: with ``--clock host`` (the robot) the published state is stamped with this host's clock
(``link.use_autopilot_time=false``), as every other node's inputs are; in simulation it carries
the autopilot's sample time, which is the sim time.

Addresses: it binds ``--bind`` (default 127.0.0.1:14540, PX4's onboard-client port) and sends
to ``--autopilot HOST:PORT`` if given (a split-network run, where the emulator is not on this
host's loopback; the bind then defaults to 0.0.0.0:14540), else to wherever the autopilot's
packets come from (PX4 SITL / MAVSDK style).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Callable

from cabletow import msgs
from cabletow.nodes import build_node
from cabletow.nodes.px4_link import MAVLINK_RX, MAVLINK_TX, Px4LinkNode
from cabletow.quadrotor.px4_protocol import STAMPED_TELEMETRY, MavlinkConnection, split_frames, telemetry_stamp
from cabletow.runtime import wire
from cabletow.runtime.process import ParamError, node_parser, parse_set
from cabletow.runtime.runner import LcmRunner

TELEMETRY_TIMEOUT_S = 0.5
"""Lockstep: longest wall-clock wait for a tick's telemetry [s]."""
PORT = 14540
"""PX4's onboard-client UDP port (``mavlink start -u 14580 -o 14540 -m onboard``)."""
AUTOPILOT_TIME = "link.use_autopilot_time"
"""The parameter the clock's stamping rule sets (:func:`clock_sets`)."""


class MavlinkShell:
    """Reads ``conn`` into the node's inbox before each step (``pre_step``), sends its frames
    (``transmit``).

    deliver: ``(channel, bytes)`` -> puts the tick's PX4_MAVLINK_RX into the node's inbox (and the log).
    lockstep: wait in ``pre_step`` for telemetry stamped with the tick (see module doc).
    wait_timeout_s: longest wall-clock wait per tick [s].
    """

    def __init__(self, node: Px4LinkNode, conn: MavlinkConnection, deliver: Callable[[str, bytes], None],
                 lockstep: bool = True, wait_timeout_s: float = TELEMETRY_TIMEOUT_S, log=None) -> None:
        self.node, self.conn, self.deliver = node, conn, deliver
        self.lockstep, self.wait_timeout_s = lockstep, wait_timeout_s
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.newest_ms = {name: -1 for name in STAMPED_TELEMETRY.values()}
        self.waiting = True
        """True while telemetry arrives every tick (so the next one is waited for). True at
        start: the first tick's telemetry is waited for too (bounded), or whether the first
        state is published would depend on which UDP packet wins the race."""
        self.timeouts = 0
        self.seq = 0

    def _read(self, frames: list[bytes]) -> None:
        for datagram in self.conn.receive_datagrams():
            for frame in split_frames(datagram):
                frames.append(frame)
                stamp = telemetry_stamp(frame)
                if stamp is not None:
                    name, ms = stamp
                    self.newest_ms[name] = max(self.newest_ms[name], ms)

    def _complete(self, tick_ms: int) -> bool:
        return all(ms >= tick_ms for ms in self.newest_ms.values())

    def pre_step(self, utime: int) -> None:
        frames: list[bytes] = []
        self._read(frames)
        tick_ms = int(round(utime / 1000))
        if self.lockstep and self.waiting and not self._complete(tick_ms):
            deadline = time.monotonic() + self.wait_timeout_s
            while not self._complete(tick_ms):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    self.timeouts += 1
                    self.log(f"px4_link: no telemetry for t={utime / 1e6:.3f}s within "
                             f"{self.wait_timeout_s:g} s; not waiting until it is back")
                    break
                self.conn.wait(remaining)
                self._read(frames)
        # wait next tick only if this tick's telemetry is complete (the stream runs at our rate)
        self.waiting = self._complete(tick_ms)
        self.node.shell_counts = {"telemetry_timeouts": self.timeouts, "send_errors": self.conn.send_errors,
                                  "rx_datagrams": self.conn.rx_packets}
        if frames:
            m = msgs.mavlink_frames_t()
            m.utime, m.seq = utime, self.seq
            m.data = b"".join(frames)
            m.n_bytes, m.n_frames = len(m.data), len(frames)
            self.seq += 1
            self.deliver(MAVLINK_RX, wire.encode(m))

    def transmit(self, data: bytes) -> None:
        """Send the frames of one encoded PX4_MAVLINK_TX, one datagram each."""
        m = wire.decode(data, msgs.mavlink_frames_t, check_finite=False)
        self.conn.send(split_frames(bytes(m.data)))


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "0.0.0.0", int(port)


def _is_loopback(host: str) -> bool:
    return host.startswith("127.") or host in ("localhost", "::1")


def parser() -> argparse.ArgumentParser:
    ap = node_parser("px4_link", "Run px4_link: PX4 telemetry (MAVLink) -> QUADROTOR_STATE (LCM), "
                                 "QUADROTOR_COMMAND (LCM) -> SET_ATTITUDE_TARGET (MAVLink).")
    ap.add_argument("--autopilot", type=_host_port, default=None, metavar="HOST:PORT",
                    help="send MAVLink to this address (default: reply to wherever the autopilot's "
                         "packets come from)")
    ap.add_argument("--bind", type=_host_port, default=None, metavar="HOST:PORT",
                    help=f"local UDP address (default 127.0.0.1:{PORT}; 0.0.0.0:{PORT} with a "
                         "non-loopback --autopilot)")
    ap.add_argument("--telemetry-timeout", type=float, default=TELEMETRY_TIMEOUT_S, metavar="S",
                    help="lockstep: longest wall-clock wait for a tick's telemetry [s] (default %(default)s)")
    return ap


def clock_sets(clock: str, sets: dict[str, str]) -> dict[str, str]:
    """``sets`` with the clock's stamping rule: on the robot (``host``) the other nodes step on
    this host's clock, so the state is stamped with it, not with PX4's time since boot (a
    different clock), unless ``link.use_autopilot_time`` (:data:`AUTOPILOT_TIME`) is set explicitly."""
    if clock == "host" and AUTOPILOT_TIME not in sets:
        return {**sets, AUTOPILOT_TIME: "false"}
    return sets


def node_from_args(args: argparse.Namespace) -> Px4LinkNode:
    """The node from ``--params-json`` and ``--set`` (and the clock's stamping rule)."""
    return build_node("px4_link", args.params_json, clock_sets(args.clock, parse_set(args.sets)))


def bind_address(args: argparse.Namespace) -> tuple[str, int]:
    if args.bind is not None:
        return args.bind
    remote_far = args.autopilot is not None and not _is_loopback(args.autopilot[0])
    return ("0.0.0.0" if remote_far else "127.0.0.1", PORT)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        node = node_from_args(args)
    except ParamError as exc:
        print(f"cabletow run px4_link: {exc}", file=sys.stderr)
        return 2
    bind = bind_address(args)
    link = node.params.link
    conn = MavlinkConnection(bind[0], bind[1], remote=args.autopilot,
                             system_id=link.system_id, component_id=link.component_id)
    lockstep = not args.no_lockstep and args.clock == "sim"
    runner: LcmRunner

    def deliver(channel: str, data: bytes) -> None:
        runner.driver.on_message(channel, data)
        runner.lc.publish(channel, data)

    def send(channel: str, data: bytes) -> None:
        shell.transmit(data)
        runner.lc.publish(channel, data)

    shell = MavlinkShell(node, conn, deliver, lockstep=lockstep, wait_timeout_s=args.telemetry_timeout)
    runner = LcmRunner(node, args.lcm_url, clock=args.clock, lockstep=lockstep, pre_step=shell.pre_step,
                       routes={MAVLINK_TX: send}, shell_inputs=(MAVLINK_RX,))
    runner.install_signal_handlers()
    try:
        runner.run()
    finally:
        conn.close()
    return 0
