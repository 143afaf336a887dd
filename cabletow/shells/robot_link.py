"""The robot link as a process: the UDP socket, the key, and the node over LCM.

``cabletow run quadruped_link`` (and ``quadrotor_link``) binds ``--bind`` (default
``0.0.0.0:17600``), sends to ``--peer HOST:PORT`` (the other computer's link; in ``sim --split``
the emulated Wi-Fi's access point), and reads the key from ``--key-file`` (default: the
``link.key`` credential systemd hands over with ``LoadCredential=``, else
``/etc/cabletow/link.key``). Around each step of :class:`~cabletow.nodes.robot_link.RobotLinkNode`
the shell hands the node the datagrams the socket received (``ROBOT_LINK_RX_<SIDE>``) and sends
those it produced (``ROBOT_LINK_TX_<SIDE>``); the peer's messages go on ``--local-lcm-url``
(default: ``--lcm-url``), the robot's own bus.

A key that is missing, shorter than 32 bytes, or readable by other users stops the process at
start with a message saying what to do (exit 2): a link that forwarded with a weak or leaked
key would look like a working one.
"""

from __future__ import annotations

import importlib
import os
import socket
import stat
import sys
import time
from pathlib import Path


from cabletow import nodes
from cabletow.codec import pack_datagrams
from cabletow.nodes import build_node
from cabletow.nodes.robot_link import RobotLinkNode
from cabletow.params import ParamError
from cabletow.robot_link.datagram import KEY_MIN_BYTES, MAX_DATAGRAM
from cabletow.runtime import wire
from cabletow.runtime.bus import Bus
from cabletow.runtime.datagram_sender import DatagramSender
from cabletow.runtime.process import address, node_parser, parse_set
from cabletow.runtime.runner import LcmRunner

LINK_PORT = 17600
"""UDP port of each computer's link [-]."""
DEFAULT_KEY_FILE = "/etc/cabletow/link.key"
CREDENTIAL = "link.key"
"""Name of the key in systemd's ``LoadCredential=`` (``$CREDENTIALS_DIRECTORY/link.key``)."""
MAX_READ_PER_STEP = 4096
"""Datagrams read from the socket per step at most (the rest wait for the next step) [-]."""


class LinkKeyError(ValueError):
    """The key cannot be used (message for the user)."""


def key_path(explicit: str | None, env: dict[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    if explicit:
        return Path(explicit)
    creds = env.get("CREDENTIALS_DIRECTORY")
    if creds and (Path(creds) / CREDENTIAL).exists():
        return Path(creds) / CREDENTIAL
    return Path(DEFAULT_KEY_FILE)


def load_key(path: Path) -> bytes:
    """The key in ``path``: hex text (as ``deploy/install.sh`` writes it) or raw bytes."""
    hint = "create one with deploy/install.sh --link-key, copy it to both computers (deploy/README.md)"
    try:
        st = path.stat()
        raw = path.read_bytes()
    except FileNotFoundError:
        raise LinkKeyError(f"no link key at {path}: {hint}") from None
    except PermissionError:
        raise LinkKeyError(f"cannot read the link key {path}: run as its owner, or hand it over with "
                        "systemd's LoadCredential=") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise LinkKeyError(f"the link key {path} is open to other users (mode {stat.S_IMODE(st.st_mode):04o}): "
                        f"chmod 600 {path}")
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < KEY_MIN_BYTES:
        raise LinkKeyError(f"the link key {path} holds {len(key)} bytes, at least {KEY_MIN_BYTES} are needed: {hint}")
    return key


class LinkShell:
    """pre_step reads the socket into the node's inbox; :meth:`send` writes its datagrams."""

    def __init__(self, node: RobotLinkNode, sock: socket.socket, peer: tuple[str, int], log=None):
        self.node, self.sock, self.peer = node, sock, peer
        self.deliver = None
        """``driver.on_message`` of the runner (set once the runner exists)."""
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.seq = 0
        self.sender = DatagramSender(sock, peer, node.name, self.log)

    def pre_step(self, utime: int) -> None:
        items = []
        for _ in range(MAX_READ_PER_STEP):
            try:
                data, _ = self.sock.recvfrom(MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ICMP port unreachable reported on the socket: the peer is not up yet
            items.append(data)
        if items and self.deliver is not None:
            m = pack_datagrams(items)
            m.utime, m.seq = utime, self.seq
            self.seq += 1
            self.deliver(self.node.rx_channel, wire.encode(m))

    def send(self, channel: str, data: bytes) -> None:  # noqa: ARG002
        self.sender.send(data)

    @property
    def send_errors(self) -> int:
        return self.sender.errors

    def post_step(self, utime: int) -> None:  # noqa: ARG002
        for line in self.node.warnings:
            self.log(line)
        self.node.warnings.clear()


def main(name: str, argv: list[str] | None = None) -> int:
    ap = node_parser(name, f"Run {name}: this robot's end of the signed robot-to-robot link.")
    ap.add_argument("--bind", default=os.environ.get("CABLETOW_LINK_BIND", f"0.0.0.0:{LINK_PORT}"),
                    help="local UDP address (default $CABLETOW_LINK_BIND or 0.0.0.0:17600)")
    ap.add_argument("--peer", default=os.environ.get("CABLETOW_LINK_PEER"),
                    help="the other computer's link, HOST:PORT (default $CABLETOW_LINK_PEER)")
    ap.add_argument("--key-file", default=None, help=f"the shared key (default: the {CREDENTIAL} credential, "
                    f"else {DEFAULT_KEY_FILE})")
    ap.add_argument("--local-lcm-url", default=None, help="the robot's own bus for the peer's messages "
                    "(default: --lcm-url)")
    args = ap.parse_args(argv)
    prog = f"cabletow run {name}"
    try:
        node = build_node(name, args.params_json, parse_set(args.sets))
        if not args.peer:
            raise ValueError("no peer: give --peer HOST:PORT or set CABLETOW_LINK_PEER (deploy/cabletow.env)")
        peer, bind = address(args.peer), address(args.bind)
        key = load_key(key_path(args.key_file))
    except (ParamError, LinkKeyError, ValueError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    assert isinstance(node, RobotLinkNode)
    if node.params.extra_channels:  # a test fixture's channels: their types are declared where they are made
        for entry in nodes.REGISTRY.values():
            if entry.fixture:
                importlib.import_module(entry.module)
    offset_us = 0 if args.clock == "sim" else (time.time_ns() - time.monotonic_ns()) // 1000
    node.attach(key, first_seq=time.time_ns() // 1000, clock_offset_us=offset_us)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(bind)
    sock.setblocking(False)
    shell = LinkShell(node, sock, peer)
    local = Bus(args.local_lcm_url) if args.local_lcm_url else None
    runner = LcmRunner(node, args.lcm_url, clock=args.clock, lockstep=not args.no_lockstep,
                       pre_step=shell.pre_step, post_step=shell.post_step)
    bus = local.publish if local is not None else runner.lc.publish
    runner.routes = {node.tx_channel: shell.send, **{c: bus for c in node.passthrough}}
    shell.deliver = runner.driver.on_message
    runner.log(f"{prog}: {bind[0]}:{bind[1]} <-> peer {peer[0]}:{peer[1]}; forwards "
               f"{', '.join(node.sends)}; accepts {', '.join(sorted(node.accepts))}")
    runner.install_signal_handlers()
    runner.run()
    return 0
