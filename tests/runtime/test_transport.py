"""Queue overflow and memq composition."""

import lcm

from cabletow import msgs
from cabletow.nodes.toy import FILTERED, SIGNAL, FilterParams, SourceParams, ToyFilter, ToySource
from cabletow.runtime.compose import Composition
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.runner import QUEUE_CAPACITY, LcmRunner


def burst(lc: lcm.LCM, n: int) -> None:
    for seq in range(n):
        m = msgs.odometry_pose_t()
        m.utime, m.seq, m.quat = seq, seq, [1.0, 0.0, 0.0, 0.0]
        lc.publish(SIGNAL, m.encode())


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


def test_overflow_beyond_queue_is_counted_not_silent() -> None:
    lc = lcm.LCM("memq://")
    driver = NodeDriver(ToyFilter())
    lc.subscribe(SIGNAL, driver.on_message)  # LCM's default queue of 30
    burst(lc, 500)
    drain(lc)
    lost = 500 - driver.counters.received
    assert lost > 0
    assert driver.counters.seq_gaps == lost - (499 - driver.last_seq[SIGNAL])


def test_memq_composition_runs_pipeline_deterministically() -> None:
    def run() -> list[float]:
        comp = Composition([ToySource(SourceParams()), ToyFilter(FilterParams(alpha=0.3))], tick_s=0.01)
        comp.run(0.5)
        return [msgs.odometry_pose_t.decode(d).p[0] for c, d in comp.published if c == FILTERED]
    a, b = run(), run()
    assert len(a) == 50
    assert a == b
    assert max(abs(x) for x in a) > 0.1  # it actually filtered the sine
