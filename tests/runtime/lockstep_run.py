"""Drive a toy two-process pipeline in lockstep and print its outputs (run inside a netns).

Used by test_multiprocess.py: python -m tests.runtime.lockstep_run N_TICKS
"""

import subprocess
import sys
import time

from cabletow.runtime.bus import Bus

from cabletow import msgs
from tests.runtime.toy_nodes import FILTERED
from cabletow.runtime.runner import DEFAULT_LCM_URL
from cabletow.runtime import wire

TICK_US = 10_000


def main(n_ticks: int) -> None:
    lc = Bus(DEFAULT_LCM_URL)
    ready: set[str] = set()
    outputs: dict[int, float] = {}
    status: dict[str, msgs.node_status_t] = {}

    def on_status(channel: str, data: bytes) -> None:
        st = msgs.node_status_t.decode(data)
        ready.add(st.process)
        status[st.process] = st

    lc.subscribe("STATUS_.*", on_status)
    lc.subscribe(FILTERED, lambda c, d: outputs.__setitem__(
        msgs.odometry_pose_t.decode(d).utime, msgs.odometry_pose_t.decode(d).p[0])).set_queue_capacity(10_000)
    procs = [subprocess.Popen([sys.executable, "-m", "cabletow.nodes", name])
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
    end = time.monotonic() + 2  # the last status reports (1 Hz at least)
    while time.monotonic() < end:
        lc.handle_timeout(50)
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(timeout=10)
    print(" ".join(repr(outputs[u]) for u in sorted(outputs)))
    f = status.get("toy_filter")
    print(f"lockstep_timeouts={f.lockstep_timeouts if f else -1} decode_errors={f.decode_errors if f else -1}")


if __name__ == "__main__":
    main(int(sys.argv[1]))
