"""Queue overflow and memq composition."""

import pathlib
import subprocess
import sys

import lcm
import pytest

from cabletow import msgs
from tests.runtime.toy_nodes import FILTERED, SIGNAL, FilterParams, SourceParams, ToyFilter, ToySource
from cabletow.runtime.compose import Composition
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime import netns, wire
from cabletow.runtime.runner import QUEUE_CAPACITY, LcmRunner

REPO = pathlib.Path(__file__).resolve().parents[2]


def burst(lc: lcm.LCM, n: int) -> None:
    for seq in range(n):
        m = msgs.odometry_pose_t()
        m.utime, m.seq, m.quat = seq, seq, [1.0, 0.0, 0.0, 0.0]
        lc.publish(SIGNAL, wire.encode(m))


def drain(lc: lcm.LCM) -> None:
    while lc.handle_timeout(0) > 0:
        pass


def test_runner_queue_holds_a_burst_far_above_lcm_default() -> None:
    dut = LcmRunner(ToyFilter(), lc=lcm.LCM("memq://"), clock="sim")
    burst(dut.lc, 1000)
    drain(dut.lc)
    assert QUEUE_CAPACITY >= 1000
    assert dut.driver.counters.received == 1000
    assert dut.driver.counters.seq_gaps == 0


OVERFLOW_SCRIPT = """
import sys, time, lcm
from tests.runtime.toy_nodes import ToyFilter, SIGNAL
from cabletow.runtime.driver import NodeDriver
from tests.runtime.test_transport import burst, drain
capacity = int(sys.argv[1])
url = "udpm://239.255.76.67:7667?ttl=0"
# A big kernel buffer on the receiver: the test is about LCM's queue, not the kernel's.
rx, tx = lcm.LCM(url + "&recv_buf_size=4194304"), lcm.LCM(url)
driver = NodeDriver(ToyFilter())
sub = rx.subscribe(SIGNAL, driver.on_message)
if capacity:
    sub.set_queue_capacity(capacity)
burst(tx, 500)
time.sleep(0.5)   # the receive thread queues everything while nobody handles
drain(rx)
print(driver.counters.received, driver.counters.seq_gaps, driver.last_seq.get(SIGNAL, -1))
"""


@pytest.mark.netns
@pytest.mark.parametrize("capacity", [0, QUEUE_CAPACITY])
def test_queue_overflow_is_counted_not_silent(capacity: int) -> None:
    cmd = netns.in_private_netns([sys.executable, "-c", OVERFLOW_SCRIPT, str(capacity)])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    received, gaps, last = map(int, out.stdout.split())
    if capacity == 0:  # LCM's default queue of 30 drops most of the burst ...
        assert received < 500
        # ... and every message lost before the last one received shows up as a sequence gap
        assert gaps == last + 1 - received
    else:
        assert (received, gaps) == (500, 0)


def test_memq_composition_runs_pipeline_deterministically() -> None:
    def run() -> list[float]:
        comp = Composition([ToySource(SourceParams()), ToyFilter(FilterParams(alpha=0.3))], tick_s=0.01)
        comp.run(0.5)
        return [msgs.odometry_pose_t.decode(d).p[0] for c, d in comp.published if c == FILTERED]
    a, b = run(), run()
    assert len(a) == 50
    assert a == b
    assert max(abs(x) for x in a) > 0.1  # it actually filtered the sine
