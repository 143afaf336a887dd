"""Run a node process under a fake systemd notify socket; print what it sent (inside a netns)."""

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time


def main() -> None:
    path = os.path.join(tempfile.mkdtemp(), "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.2)
    env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}
    proc = subprocess.Popen([sys.executable, "-m", "cabletow.nodes", "toy_source", "--clock", "host"], env=env)
    got: list[str] = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any("WATCHDOG=1" in g for g in got):
        try:
            got.append(sock.recv(4096).decode())
        except socket.timeout:
            pass
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=20)
    try:
        while True:
            got.append(sock.recv(4096).decode())
    except socket.timeout:
        pass
    print(json.dumps({"rc": rc, "messages": got}))


if __name__ == "__main__":
    main()
