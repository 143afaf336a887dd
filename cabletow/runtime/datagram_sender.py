"""Sending a step's UDP datagrams (one ``link_datagrams_t``) to one address, for the shells that
own a socket (the robot link's, unitree_link's)."""

from __future__ import annotations

import socket
from typing import Callable

from cabletow import msgs
from cabletow.codec import split_datagrams
from cabletow.runtime import wire


class DatagramSender:
    """A failed send (no route yet, buffer full) is counted in ``errors`` and each new error
    logged once: the loop goes on, as a lossy link would."""

    def __init__(self, sock: socket.socket, address: tuple[str, int], name: str, log: Callable[[str], None]):
        self.sock, self.address, self.name, self.log = sock, address, name, log
        self.errors = 0
        self._last_error = ""

    def send(self, data: bytes) -> None:
        """Send each datagram of the encoded ``link_datagrams_t`` ``data``."""
        for datagram in split_datagrams(wire.decode(data, msgs.link_datagrams_t)):
            try:
                self.sock.sendto(datagram, self.address)
            except OSError as exc:
                self.errors += 1
                if str(exc) != self._last_error:
                    self._last_error = str(exc)
                    self.log(f"{self.name}: sending to {self.address[0]}:{self.address[1]} failed: {exc}")
