"""unitree_link as a process: the UDP socket to the A1's motion controller, and the node over LCM.

``cabletow run unitree_link`` binds ``--bind`` (default ``$CABLETOW_A1_BIND``, else
``0.0.0.0:8080``, the SDK's local port for low-level control) and sends to ``--robot``
(default ``$CABLETOW_A1_ADDRESS``, else ``192.168.123.10:8007``, the A1's motion controller).
Around each step of :class:`~cabletow.nodes.unitree_link.UnitreeLinkNode` the shell hands the
node the LowState datagrams the socket received (``UNITREE_UDP_RX``) and sends the LowCmd it
produced (``UNITREE_UDP_TX``); both channels are also published, for the log.

The robot answers each LowCmd with a LowState, so the loop runs at the rate this process
sends. In lockstep (sim clock) ``pre_step`` first waits, bounded by ``--state-timeout`` of wall
time, for the LowState of the step's tick (the sim plant's A1 emulator sends it right after the
tick's SIM_CLOCK); it waits only while the robot is heard, so a silent robot costs this process
one time-out, not one per tick. Datagrams from any other address than ``--robot`` are counted
and dropped.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import sys
import time

from cabletow.codec import pack_datagrams
from cabletow.nodes import build_node
from cabletow.nodes.unitree_link import RX, TX, UnitreeLinkNode
from cabletow.params import ParamError
from cabletow.runtime import wire
from cabletow.runtime.datagram_sender import DatagramSender
from cabletow.runtime.process import address, node_parser, parse_set
from cabletow.runtime.runner import LcmRunner
from cabletow.unitree import protocol as P

MAX_READ_PER_STEP = 64
"""Datagrams read per step at most [-] (the robot sends one per command)."""
STATE_TIMEOUT_S = 0.5
"""Lockstep: longest wall-clock wait for a tick's LowState [s]."""


def state_tick(data: bytes) -> int | None:
    """The ``tick`` of a LowState datagram, unchecked (the node checks the CRC)."""
    if len(data) != P.LOW_STATE_SIZE:
        return None
    return struct.unpack_from("<I", data, P.OFFSETS["low_state.tick"])[0]


class UnitreeShell:
    """pre_step reads the socket into the node's inbox; :meth:`send` writes its LowCmd."""

    def __init__(self, node: UnitreeLinkNode, sock: socket.socket, robot: tuple[str, int], lockstep: bool,
                 wait_timeout_s: float = STATE_TIMEOUT_S, log=None):
        self.node, self.sock, self.robot = node, sock, robot
        self.lockstep, self.wait_timeout_s = lockstep, wait_timeout_s
        self.deliver = None
        """``driver.on_message`` of the runner (set once the runner exists)."""
        self.publish = None
        """Publishes on the LCM bus (set once the runner exists): the datagrams go in the log."""
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.waiting = True
        """Lockstep: wait for the tick's LowState (True while the robot is heard)."""
        self.timeouts = self.foreign = 0
        self.seq = 0
        self.sender = DatagramSender(sock, robot, "unitree_link", self.log)

    def _read(self, items: list[bytes]) -> None:
        for _ in range(MAX_READ_PER_STEP):
            try:
                data, sender = self.sock.recvfrom(P.LOW_STATE_SIZE + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # ICMP port unreachable reported on the socket: the robot is not up yet
            self._keep(items, data, sender)

    def _keep(self, items: list[bytes], data: bytes, sender: tuple[str, int]) -> None:
        if sender == self.robot:
            items.append(data)
        else:
            self.foreign += 1  # only the motion controller speaks for the motors

    def pre_step(self, utime: int) -> None:
        items: list[bytes] = []
        self._read(items)
        tick = utime & 0xFFFFFFFF
        has_tick = lambda: any(state_tick(d) == tick for d in items)  # noqa: E731
        if self.lockstep and self.waiting and not has_tick():
            deadline = time.monotonic() + self.wait_timeout_s
            while not has_tick():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    self.timeouts += 1
                    self.log(f"unitree_link: no LowState for t={utime / 1e6:.3f}s within {self.wait_timeout_s:g} s; "
                             "not waiting until it is back")
                    break
                select.select([self.sock], [], [], remaining)
                self._read(items)
        # a robot heard this step is waited for next tick, even if this tick's state came late
        self.waiting = bool(items) or not self.lockstep
        self.node.shell_counts = {"state_timeouts": self.timeouts, "send_errors": self.sender.errors,
                                  "foreign_datagrams": self.foreign}
        if items and self.deliver is not None:
            m = pack_datagrams(items)
            m.utime, m.seq = utime, self.seq
            self.seq += 1
            data = wire.encode(m)
            self.deliver(RX, data)
            if self.publish is not None:
                self.publish(RX, data)

    def send(self, channel: str, data: bytes) -> None:
        self.sender.send(data)
        if self.publish is not None:
            self.publish(channel, data)


def main(argv: list[str] | None = None) -> int:
    ap = node_parser("unitree_link", "Run unitree_link: LOW_CMD (LCM) -> the A1's LowCmd datagrams (UDP), "
                                     "its LowState datagrams -> LOW_STATE.")
    ap.add_argument("--bind", default=os.environ.get("CABLETOW_A1_BIND", f"0.0.0.0:{P.LOCAL_PORT}"),
                    help=f"local UDP address (default $CABLETOW_A1_BIND or 0.0.0.0:{P.LOCAL_PORT})")
    ap.add_argument("--robot", default=os.environ.get("CABLETOW_A1_ADDRESS", f"{P.ROBOT_IP}:{P.ROBOT_PORT}"),
                    help=f"the A1's motion controller (default $CABLETOW_A1_ADDRESS or {P.ROBOT_IP}:{P.ROBOT_PORT})")
    ap.add_argument("--state-timeout", type=float, default=STATE_TIMEOUT_S, metavar="S",
                    help="lockstep: longest wall-clock wait for a tick's LowState [s] (default %(default)s)")
    args = ap.parse_args(argv)
    try:
        node = build_node("unitree_link", args.params_json, parse_set(args.sets))
        robot, bind = address(args.robot), address(args.bind)
    except (ParamError, ValueError) as exc:
        print(f"cabletow run unitree_link: {exc}", file=sys.stderr)
        return 2
    assert isinstance(node, UnitreeLinkNode)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(bind)
    sock.setblocking(False)
    lockstep = not args.no_lockstep and args.clock == "sim"
    shell = UnitreeShell(node, sock, robot, lockstep, args.state_timeout)
    runner = LcmRunner(node, args.lcm_url, clock=args.clock, lockstep=lockstep, pre_step=shell.pre_step,
                       routes={TX: shell.send}, shell_inputs=(RX,))
    shell.deliver, shell.publish = runner.driver.on_message, runner.lc.publish
    runner.log(f"cabletow run unitree_link: {bind[0]}:{bind[1]} <-> A1 {robot[0]}:{robot[1]} ({P.SDK_VERSION})")
    runner.install_signal_handlers()
    try:
        runner.run()
    finally:
        sock.close()
    return 0
