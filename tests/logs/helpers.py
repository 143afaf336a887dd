"""Shared helpers for the log tests: deterministic payloads, a publisher, and a driver that
runs publisher -> recorder as separate processes inside a private network namespace.

Run as ``python -m tests.logs.helpers record|kill OUT_JSON ...`` (inside ``unshare -rn``).
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time
from cabletow.runtime.netns import in_private_netns
from cabletow.runtime import wire

ROOT = pathlib.Path(__file__).resolve().parents[2]
URL = "udpm://239.255.76.67:7667?ttl=0"
UNKNOWN_PAYLOAD_CHANNEL = "JUNK"


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT), e.get("PYTHONPATH", "")])
    e.pop("LCM_DEFAULT_URL", None)
    return e


def netns_available() -> bool:
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run(netns_argv(["true"]), capture_output=True, check=False)
    return r.returncode == 0


def netns_argv(argv: list[str]) -> list[str]:
    return in_private_netns(argv)


def payload(i: int, utime: int | None = None) -> tuple[str, bytes]:
    """The i-th message of the test stream: channel and encoded payload (deterministic)."""
    from cabletow import msgs

    k = i % 5
    if k in (0, 1):
        m = msgs.base_state_t()
        m.seq, m.utime = i, utime if utime is not None else i
        m.p = [0.001 * i, 0.0, 0.3]
        return "BASE_STATE", wire.encode(m)
    if k == 2:
        m = msgs.sim_clock_t()
        m.seq, m.utime, m.tick_us = i, utime if utime is not None else i, 2000
        return "SIM_CLOCK", wire.encode(m)
    if k == 3:
        m = msgs.node_status_t()
        m.seq, m.utime, m.process = i, utime if utime is not None else i, "quadruped_mpc"
        m.n_values, m.keys, m.values = 1, ["iterations"], [float(i % 17)]
        return "STATUS_QUADRUPED_MPC", wire.encode(m)
    # a payload of a type nobody registered: must still be recorded
    return UNKNOWN_PAYLOAD_CHANNEL, b"\x01\x02\x03\x04\x05\x06\x07\x08" + i.to_bytes(4, "little")


def _start_recorder(out: str, *extra: str) -> subprocess.Popen:
    rec = subprocess.Popen(
        [sys.executable, "-m", "cabletow.mcaplog.recorder", "--out", out, "--lcm-url", URL,
         *extra],
        stdout=subprocess.PIPE, text=True, env=env(),
    )
    assert rec.stdout is not None
    line = rec.stdout.readline().strip()
    if line != "recorder: ready":
        rec.kill()
        raise RuntimeError(f"recorder did not start: {line!r}")
    return rec


def _publish(lc, i: int, utime: int | None = None) -> None:
    ch, data = payload(i, utime)
    lc.publish(ch, data)


def drive_record(out: str, n: int, rate_hz: float, result: str) -> None:
    """Recorder process + this process publishing ``n`` messages; SIGTERM, then counts."""
    import lcm

    rec = _start_recorder(out, "--chunk-size", "16384", "--meta", "run.scenario=indoor",
                          "--meta", "run.payload.mass=1.5")
    lc = lcm.LCM(URL)
    t0 = time.perf_counter()
    for i in range(n):
        _publish(lc, i)
        while time.perf_counter() < t0 + (i + 1) / rate_hz:
            pass
    time.sleep(0.3)
    rec.send_signal(signal.SIGTERM)
    tail = rec.stdout.read()  # type: ignore[union-attr]
    rc = rec.wait()
    pathlib.Path(result).write_text(json.dumps({"rc": rc, "tail": tail, "sent": n}))


def drive_kill(out: str, rate_hz: float, kill_after_s: float, result: str) -> None:
    """Publish with utime = wall clock [us]; kill -9 the recorder after ``kill_after_s``."""
    import lcm

    rec = _start_recorder(out, "--flush-period", "0.5")
    lc = lcm.LCM(URL)
    t0 = time.perf_counter()
    i = 0
    kill_us = None
    while True:
        now = time.perf_counter()
        if kill_us is None and now - t0 >= kill_after_s:
            kill_us = time.time_ns() // 1000
            rec.send_signal(signal.SIGKILL)
            rec.wait()
            break
        _publish(lc, i, time.time_ns() // 1000)
        i += 1
        while time.perf_counter() < t0 + i / rate_hz:
            pass
    pathlib.Path(result).write_text(json.dumps({"kill_us": kill_us, "sent": i,
                                                "rc": rec.returncode}))


def run_in_netns(*args: str, timeout: float = 60) -> None:
    argv = [sys.executable, "-m", "tests.logs.helpers", *args]
    r = subprocess.run(netns_argv(argv), capture_output=True, text=True, env=env(),
                       cwd=ROOT, timeout=timeout, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"netns run failed ({r.returncode}): {r.stderr[-3000:]}")


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:]
    if cmd == "record":
        drive_record(rest[0], int(rest[1]), float(rest[2]), rest[3])
    elif cmd == "kill":
        drive_kill(rest[0], float(rest[1]), float(rest[2]), rest[3])
    else:
        raise SystemExit(f"unknown command {cmd}")
