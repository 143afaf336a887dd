"""``cabletow bench`` entry ``unitree_link.step``: one step of unitree_link's node at 500 Hz, a
LowState datagram in (CRC, plausibility, conversion), LOW_STATE and one LowCmd datagram out
(safety, packing, CRC)."""

from __future__ import annotations

import time

import numpy as np

from cabletow import codec
from cabletow.bench_timing import summarise
from cabletow.codec import pack_datagrams
from cabletow.models import a1
from cabletow.nodes.unitree_link import LOW_CMD, RX, UnitreeLinkNode
from cabletow.runtime.node import Inbox
from cabletow.types import LowCommand
from cabletow.unitree import protocol as P


def bench_unitree_link(n: int = 5_000) -> dict:
    node = UnitreeLinkNode()
    rng = np.random.default_rng(0)
    times = []
    for k in range(n):
        t = 0.002 * (k + 1)
        q = a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.01, 12)
        state = P.LowState(np.array([1.0, 0, 0, 0]), rng.normal(0, 0.1, 3), np.array([0, 0, 9.81]), q,
                           rng.normal(0, 0.5, 12), rng.normal(0, 3, 12), np.full(4, 30.0), round(t * 1e6)).pack()
        cmd = codec.low_cmd_to_msg(LowCommand(t - 0.002, rng.normal(0, 3, 12), q, np.zeros(12), np.full(12, 5.0),
                                              np.full(12, 1.0)))
        inbox = Inbox({LOW_CMD: cmd, RX: None}, {}, {RX: [pack_datagrams([state])]})
        t0 = time.perf_counter()
        node.step(t, inbox)
        times.append(time.perf_counter() - t0)
    return summarise(times, warmup=200, rate_hz=500)
