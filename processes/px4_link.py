"""px4_link: the quadrotor's offboard MAVLink client as a process (the node is
:mod:`cabletow.nodes.px4_link`; the link logic :mod:`cabletow.quadrotor.px4_link`).

The shell owns the UDP socket (pymavlink codec, :class:`MavlinkConnection`) and hands the node
what it read (``pre_step``) and sends what the node produced (``post_step``) around each
:class:`~cabletow.runtime.runner.LcmRunner` step. In lockstep (sim clock) ``pre_step`` waits,
bounded by ``--telemetry-timeout`` of wall time, until the autopilot's telemetry stamped with
this tick is in (the sim plant's emulator sends it when it polls at the start of each tick); it
waits only while that telemetry has been arriving at the previous tick, so a silent link costs
one time-out, not one per tick.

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

from cabletow.nodes.px4_link import Px4LinkNode
from cabletow.quadrotor.px4_link import MavlinkConnection
from cabletow.runtime.process import build_node as build_registered_node, node_parser, parse_set
from cabletow.runtime.runner import LcmRunner

TELEMETRY = ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED")
"""Messages whose ``time_boot_ms`` marks the tick's telemetry as complete."""


class MavlinkShell:
    """pre_step / post_step hooks doing px4_link's MAVLink I/O on ``conn``.

    lockstep: wait in ``pre_step`` for telemetry stamped with the tick (see module doc).
    wait_timeout_s: longest wall-clock wait per tick [s].
    """

    def __init__(self, node: Px4LinkNode, conn: MavlinkConnection, lockstep: bool = True,
                 wait_timeout_s: float = 0.5, log=None) -> None:
        self.node = node
        self.conn = conn
        self.lockstep = lockstep
        self.wait_timeout_s = wait_timeout_s
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.newest_ms = {name: -1 for name in TELEMETRY}
        self.period_ms = int(round(node.period_s * 1000))
        self.waiting = True
        """True while telemetry arrives every tick (so the next one is waited for). True at
        start: the first tick's telemetry is waited for too (bounded), or whether the first
        state is published would depend on which UDP packet wins the race."""
        self.timeouts = 0
        self.sent = 0
        self.received = 0

    def _note(self, msgs: list) -> None:
        for m in msgs:
            name = m.get_type()
            if name in self.newest_ms:
                self.newest_ms[name] = max(self.newest_ms[name], int(m.time_boot_ms))

    def _complete(self, tick_ms: int) -> bool:
        return all(ms >= tick_ms for ms in self.newest_ms.values())

    def pre_step(self, utime: int) -> None:
        msgs = self.conn.receive()
        self._note(msgs)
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
                more = self.conn.receive()
                self._note(more)
                msgs += more
        # wait next tick only if this tick's telemetry is complete (the stream runs at our rate)
        self.waiting = self._complete(tick_ms)
        self.received += len(msgs)
        self.node.feed(msgs)

    def post_step(self, utime: int) -> None:
        self.sent += self.conn.send(self.node.take_outbound())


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
                    help="local UDP address (default 127.0.0.1:14540; 0.0.0.0:14540 with a "
                         "non-loopback --autopilot)")
    ap.add_argument("--telemetry-timeout", type=float, default=0.5, metavar="S",
                    help="lockstep: longest wall-clock wait for a tick's telemetry [s] (default %(default)s)")
    return ap


def build_node(args: argparse.Namespace) -> Px4LinkNode:
    """The node from ``--params-json`` and ``--set`` (and the clock's stamping rule)."""
    sets = parse_set(args.sets)
    if args.clock == "host" and "link.use_autopilot_time" not in sets:
        # On the robot the other nodes step on this host's clock: stamp the state with it, not
        # with PX4's time since boot (a different clock).
        sets["link.use_autopilot_time"] = "false"
    return build_registered_node("px4_link", args.params_json, sets)


def bind_address(args: argparse.Namespace) -> tuple[str, int]:
    if args.bind is not None:
        return args.bind
    remote_far = args.autopilot is not None and not _is_loopback(args.autopilot[0])
    return ("0.0.0.0" if remote_far else "127.0.0.1", 14540)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    node = build_node(args)
    bind = bind_address(args)
    link = node.params.link
    conn = MavlinkConnection(bind[0], bind[1], remote=args.autopilot,
                             system_id=link.system_id, component_id=link.component_id)
    lockstep = not args.no_lockstep and args.clock == "sim"
    shell = MavlinkShell(node, conn, lockstep=lockstep, wait_timeout_s=args.telemetry_timeout)
    runner = LcmRunner(node, args.lcm_url, clock=args.clock, lockstep=lockstep,
                       pre_step=shell.pre_step, post_step=shell.post_step)
    runner.install_signal_handlers()
    try:
        runner.run()
    finally:
        conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
