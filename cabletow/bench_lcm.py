"""``lcm.hop_latency``: two processes, a ~500-byte message, round trip / 2.

Run inside a private network namespace (``python -m cabletow.bench_lcm``, wrapped by
:func:`cabletow.runtime.netns.in_private_netns`); prints one JSON entry.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import lcm
import numpy as np

from cabletow.runtime.runner import DEFAULT_LCM_URL

PING, PONG = "BENCH_PING", "BENCH_PONG"


def echo(url: str, count: int) -> None:
    lc = lcm.LCM(url)
    seen = [0]

    def on_ping(channel: str, data: bytes) -> None:
        lc.publish(PONG, data)
        seen[0] += 1

    lc.subscribe(PING, on_ping).set_queue_capacity(1000)
    print("ready", flush=True)
    deadline = time.monotonic() + 60
    while seen[0] < count and time.monotonic() < deadline:
        lc.handle_timeout(100)


def measure(url: str = DEFAULT_LCM_URL, count: int = 2000, payload_bytes: int = 500) -> dict:
    child = subprocess.Popen([sys.executable, "-m", "cabletow.bench_lcm", "--echo", url, str(count + 50)],
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    child.stdout.readline()
    lc = lcm.LCM(url)
    got: list[float] = []
    lc.subscribe(PONG, lambda c, d: got.append(time.perf_counter())).set_queue_capacity(1000)
    payload = bytes(payload_bytes)
    hops_us = []
    for i in range(count + 50):
        got.clear()
        t0 = time.perf_counter()
        lc.publish(PING, payload)
        while not got:
            if lc.handle_timeout(200) <= 0:
                break
        if got and i >= 50:  # warm-up excluded
            hops_us.append((got[0] - t0) / 2 * 1e6)
    child.wait(timeout=30)
    arr = np.asarray(hops_us)
    return {"p50": round(float(np.percentile(arr, 50)), 1), "p99": round(float(np.percentile(arr, 99)), 1),
            "unit": "us", "payload_bytes": payload_bytes, "round_trips": int(arr.size),
            "lost": count - int(arr.size), "method": "round trip / 2 between two processes, udpm on loopback"}


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--echo":
        echo(sys.argv[2], int(sys.argv[3]))
    else:
        print(json.dumps(measure()))
