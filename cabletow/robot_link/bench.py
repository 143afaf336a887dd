"""``cabletow bench`` entries ``link.sign`` and ``link.verify``: one exchange message (a 10-sample
predicted trajectory, the largest the link carries often) signed, and checked by a receiver
(parse, MAC, window, freshness), per message."""

from __future__ import annotations

import os
import time

from cabletow import msgs
from cabletow.bench_timing import summarise
from cabletow.robot_link import datagram as D
from cabletow.runtime import wire


def bench_link(n: int = 20_000) -> dict:
    m = msgs.predicted_trajectory_t()
    m.n, m.dt, m.utime, m.t0_utime = 10, 0.03, 1, 1
    m.p, m.v = [[0.1 * k, 0.0, 0.4] for k in range(10)], [[1.0, 0.0, 0.0]] * 10
    payload = wire.encode(m)
    key = os.urandom(32)
    sign_s, verify_s, datagrams = [], [], []
    for k in range(n):
        d = D.Datagram(1, D.DATA, 1_000 + k, 5_000_000, 0, 0, "QUADROTOR_TRAJECTORY", payload)
        t0 = time.perf_counter()
        datagrams.append(D.sign(key, d))
        sign_s.append(time.perf_counter() - t0)
    receiver = D.Receiver(key, 1, max_skew_us=500_000, started_us=0)
    for data in datagrams:
        t0 = time.perf_counter()
        result = receiver.check(data, 5_000_000)
        verify_s.append(time.perf_counter() - t0)
        assert isinstance(result, D.Datagram)
    out = {}
    for name, times in (("link.sign", sign_s), ("link.verify", verify_s)):
        out[name] = summarise(times, warmup=200, datagram_bytes=len(datagrams[0]))
    return out
