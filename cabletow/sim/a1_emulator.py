"""The sim plant's A1 motion controller: the legged SDK 3.2 low-level protocol over UDP.

What a real A1 does at its low-level port (192.168.123.10:8007), on the address given: it
receives LowCmd datagrams (size, level and CRC checked; a bad one is counted and ignored) and
sends LowState datagrams, to the address the commands come from once one has been heard (the
SDK client's), before that to ``remote``. The plant sends one LowState per control tick, its
``tick`` the sim time in µs; unitree_link writes the tick it answers into each LowCmd's
``reserve`` word, which is how lockstep knows the tick's command is in.
"""

from __future__ import annotations

import collections
import select
import socket

from cabletow import types as T
from cabletow.unitree import protocol as P
from cabletow.unitree.convert import low_command_from_sdk, sdk_from_low_state


class A1Emulator:
    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", P.ROBOT_PORT),
                 remote: tuple[str, int] = ("127.0.0.1", P.LOCAL_PORT), newton_per_count: float = 1.0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.remote = remote
        self.newton_per_count = newton_per_count
        self.command: P.LowCmd | None = None
        """The newest valid LowCmd."""
        self.answered_tick = -1
        """``reserve`` of the newest valid LowCmd: the tick [µs, 32 bits] it answers."""
        self.counters: collections.Counter = collections.Counter()

    def send_state(self, state: T.LowState, tick_us: int) -> bytes:
        data = sdk_from_low_state(state, tick_us, self.newton_per_count).pack()
        self.resend(data)
        return data

    def resend(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.remote)
            self.counters["tx_datagrams"] += 1
        except OSError:
            self.counters["tx_errors"] += 1  # unitree_link not up yet (ICMP): the next tick tries again

    def poll(self) -> bool:
        """Read every waiting datagram; True if a valid LowCmd came."""
        got = False
        while True:
            try:
                data, sender = self.sock.recvfrom(P.LOW_CMD_SIZE + 1)
            except (BlockingIOError, InterruptedError):
                return got
            except OSError:
                return got  # an ICMP error reported on the socket: the rest next tick
            try:
                cmd = P.LowCmd.unpack(data)
            except P.ProtocolError:
                self.counters["rejected_malformed"] += 1
                continue
            self.command, self.answered_tick, self.remote = cmd, cmd.reserve, sender
            self.counters["rx_datagrams"] += 1
            got = True

    def wait(self, timeout_s: float) -> None:
        select.select([self.sock], [], [], max(0.0, timeout_s))

    def low_command(self, t: float) -> T.LowCommand | None:
        """The newest command as the motors apply it, received at ``t`` [s]."""
        return None if self.command is None else low_command_from_sdk(self.command, t)

    def close(self) -> None:
        self.sock.close()
