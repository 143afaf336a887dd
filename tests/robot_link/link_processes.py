"""Two robot-link processes on one host as on two computers (run inside a private netns by
tests/robot_link/test_link_processes.py): each computer's bus is its own LCM group, the links
speak UDP on loopback. ``python -m tests.robot_link.link_processes SCENARIO`` prints one JSON
line of what it saw."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter

from cabletow.runtime.bus import Bus

from cabletow import msgs
from cabletow.robot_link import datagram as D
from cabletow.runtime import wire

BUS = {"quadruped": "udpm://239.255.76.67:7701?ttl=0", "quadrotor": "udpm://239.255.76.68:7702?ttl=0"}
PORT = {"quadruped": 17701, "quadrotor": 17702}


def key_file(folder: str, name: str, key: bytes) -> str:
    path = os.path.join(folder, name)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex())
    return path


STARTED: list[subprocess.Popen] = []


def start(side: str, key_path: str, peer_port: int) -> subprocess.Popen:
    STARTED.append(subprocess.Popen([sys.executable, "-m", f"processes.{side}_link", "--lcm-url", BUS[side], "--clock", "host",
                             "--bind", f"127.0.0.1:{PORT[side]}", "--peer", f"127.0.0.1:{peer_port}",
                             "--key-file", key_path], stderr=subprocess.PIPE, text=True))
    return STARTED[-1]


def trajectory(robot: int, marker: float) -> msgs.predicted_trajectory_t:
    m = msgs.predicted_trajectory_t()
    m.utime = m.t0_utime = time.monotonic_ns() // 1000  # a robot's processes stamp with its monotonic clock
    m.robot, m.n, m.dt = robot, 1, 0.03
    m.p, m.v = [[marker, 0.0, 0.4]], [[0.0, 0.0, 0.0]]
    return m


class Buses:
    def __init__(self) -> None:
        self.lc = {side: Bus(url) for side, url in BUS.items()}
        self.got: dict[str, list[tuple[str, object]]] = {side: [] for side in BUS}
        self.status: dict[str, dict[str, float]] = {}
        for side, lc in self.lc.items():
            for ch in ("QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY", "LOW_STATE"):
                lc.subscribe(ch, lambda c, d, side=side: self.got[side].append(
                    (c, wire.decode(d, msgs.predicted_trajectory_t if "TRAJ" in c else msgs.low_state_t))))
            lc.subscribe("STATUS_.*_LINK", self._on_status)

    def _on_status(self, channel: str, data: bytes) -> None:
        s = wire.decode(data, msgs.node_status_t)
        self.status[s.process] = dict(zip(s.keys, s.values))

    def pump(self, seconds: float, each=None, period: float = 0.01) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if each:
                each()
            for lc in self.lc.values():
                while lc.handle_timeout(0) > 0:
                    pass
            time.sleep(period)

    def markers(self, side: str, channel: str) -> list[float]:
        return [m.p[0][0] for c, m in self.got[side] if c == channel]


def stop(*procs: subprocess.Popen) -> list[str]:
    errs = []
    for p in procs:
        p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            errs.append(p.communicate(timeout=10)[1])
        except subprocess.TimeoutExpired:
            p.kill()
            errs.append(p.communicate()[1])
    return errs


def forward(mismatch: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        k1 = key_file(tmp, "a.key", os.urandom(32))
        k2 = key_file(tmp, "b.key", os.urandom(32)) if mismatch else k1
        procs = [start("quadruped", k1, PORT["quadrotor"]), start("quadrotor", k2, PORT["quadruped"])]
        buses = Buses()
        buses.pump(3.0)  # both up and (with one key) authenticated
        n = Counter()

        def each() -> None:
            n["tick"] += 1
            if n["tick"] % 3 == 0:
                buses.lc["quadruped"].publish("QUADRUPED_TRAJECTORY", wire.encode(trajectory(0, n["tick"])))
            buses.lc["quadrotor"].publish("QUADROTOR_TRAJECTORY", wire.encode(trajectory(1, n["tick"])))
            low = msgs.low_state_t()
            low.utime = time.monotonic_ns() // 1000
            low.imu_quat = [1.0, 0.0, 0.0, 0.0]
            buses.lc["quadruped"].publish("LOW_STATE", wire.encode(low))
        buses.pump(2.0, each)
        buses.pump(1.0)
        errs = stop(*procs)
        return {"published": n["tick"], "quadruped_to_quadrotor": len(buses.markers("quadrotor", "QUADRUPED_TRAJECTORY")),
                "quadrotor_to_quadruped": len(buses.markers("quadruped", "QUADROTOR_TRAJECTORY")),
                "low_state_crossed": sum(1 for c, _ in buses.got["quadrotor"] if c == "LOW_STATE"),
                "status": buses.status, "stderr": errs, "returncodes": [p.returncode for p in procs]}


def restart() -> dict:
    """The test plays the quadrotor's link itself (it holds the key), kills and restarts the
    quadruped's link, and sends datagrams recorded before the restart again."""
    key = os.urandom(32)
    with tempfile.TemporaryDirectory() as tmp:
        path = key_file(tmp, "k.key", key)
        link = start("quadruped", path, PORT["quadrotor"])
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", PORT["quadrotor"]))
        buses = Buses()
        sent: list[bytes] = []
        seq = [time.time_ns() // 1000]
        marker = [0]

        def each() -> None:
            marker[0] += 1
            now = time.time_ns() // 1000   # the link's stamps and times are on the shared (realtime) clock
            m = trajectory(1, marker[0])
            m.utime = m.t0_utime = now
            payload = wire.encode(m)
            data = D.sign(key, D.Datagram(1, D.DATA, seq[0], now, 0, 0, "QUADROTOR_TRAJECTORY", payload))
            seq[0] += 1
            sent.append(data)
            peer.sendto(data, ("127.0.0.1", PORT["quadruped"]))
        buses.pump(2.5, each, period=0.04)
        for data in sent[-10:]:  # the same datagrams again, to the running link: in its window
            peer.sendto(data, ("127.0.0.1", PORT["quadruped"]))
        buses.pump(1.0)
        before = buses.markers("quadruped", "QUADROTOR_TRAJECTORY")
        status_before = dict(buses.status.get("quadruped_link", {}))
        link.send_signal(signal.SIGKILL)
        link.wait()
        link = start("quadruped", path, PORT["quadrotor"])
        buses.status.clear()
        buses.pump(3.0)  # the new process is up (its window is empty)
        n_old = len(sent)
        for data in sent:  # everything recorded before the restart
            peer.sendto(data, ("127.0.0.1", PORT["quadruped"]))
        buses.pump(2.0, each, period=0.04)  # and fresh ones from the live peer
        buses.pump(1.0)
        after = buses.markers("quadruped", "QUADROTOR_TRAJECTORY")[len(before):]
        stop(link)
        return {"sent_before": n_old, "received_before": len(before), "received_after": after,
                "status_before": status_before, "status_after": buses.status.get("quadruped_link", {})}


def bad_key(kind: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "k.key")
        if kind == "short":
            key_file(tmp, "k.key", os.urandom(8))
        elif kind == "open":
            key_file(tmp, "k.key", os.urandom(32))
            os.chmod(path, 0o644)
        p = start("quadruped", path, PORT["quadrotor"])
        try:
            _, err = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
        return {"returncode": p.returncode, "stderr": err}


if __name__ == "__main__":
    import faulthandler
    faulthandler.dump_traceback_later(90, exit=True)  # a hang shows where, inside the test's timeout
    scenario = sys.argv[1]
    try:
        if scenario in ("forward", "mismatch"):
            out = forward(mismatch=scenario == "mismatch")
        elif scenario == "restart":
            out = restart()
        else:
            out = bad_key(scenario)
    finally:
        for proc in STARTED:
            if proc.poll() is None:
                proc.kill()
    print(json.dumps(out))
