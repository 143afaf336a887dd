"""Drive a toy two-process pipeline in lockstep and print its outputs (run inside a netns).

Used by test_multiprocess.py: python -m tests.runtime.lockstep_run N_TICKS
"""

import subprocess
import sys
import time

import lcm

from cabletow import msgs
from cabletow.nodes.toy import FILTERED
from cabletow.runtime.runner import DEFAULT_LCM_URL
from cabletow.runtime import wire

TICK_US = 10_000


def main(n_ticks: int) -> None:
    lc = lcm.LCM(DEFAULT_LCM_URL)
    ready: set[str] = set()
    outputs: dict[int, float] = {}
    lc.subscribe("STATUS_.*", lambda c, d: ready.add(msgs.node_status_t.decode(d).process))
    lc.subscribe(FILTERED, lambda c, d: outputs.__setitem__(
        msgs.odometry_pose_t.decode(d).utime, msgs.odometry_pose_t.decode(d).p[0])).set_queue_capacity(10_000)
    procs = [subprocess.Popen([sys.executable, "-m", "cabletow.runtime.process", name])
             for name in ("toy_filter", "toy_source")]
    deadline = time.monotonic() + 30
    while ready != {"toy_filter", "toy_source"} and time.monotonic() < deadline:
        lc.handle_timeout(100)
    for k in range(n_ticks):
        tick = msgs.sim_clock_t()
        tick.utime, tick.seq, tick.tick_us, tick.lockstep = k * TICK_US, k, TICK_US, True
        lc.publish("SIM_CLOCK", wire.encode(tick))
        wait_until = time.monotonic() + 5
        while k * TICK_US not in outputs and time.monotonic() < wait_until:
            lc.handle_timeout(50)
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(timeout=10)
    print(" ".join(repr(outputs[u]) for u in sorted(outputs)))


if __name__ == "__main__":
    main(int(sys.argv[1]))
