"""NodeDriver: bad input never kills the loop, counters move, fallbacks are used."""

import math

from cabletow import msgs
from tests.runtime.toy_nodes import FILTERED, SIGNAL, FilterParams, ToyFilter
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.node import Input, to_utime
from cabletow.runtime import wire


def signal(utime: int, seq: int, value: float = 1.0, p2: float = 0.0) -> bytes:
    m = msgs.odometry_pose_t()
    m.utime, m.seq = utime, seq
    m.p = [value, 0.0, p2]
    m.quat = [1.0, 0.0, 0.0, 0.0]
    return wire.encode(m)


def filtered_value(out) -> float:
    (channel, data), = out
    assert channel == FILTERED
    return msgs.odometry_pose_t.decode(data).p[0]


def make():
    dut = NodeDriver(ToyFilter(FilterParams(alpha=0.5)))
    return dut


def test_nominal_step_filters_input() -> None:
    dut = make()
    dut.on_message(SIGNAL, signal(0, 0, 1.0))
    assert filtered_value(dut.step(0)) == 0.5
    assert dut.node.fallback == ""


def test_decode_errors_are_counted_and_dropped() -> None:
    dut = make()
    dut.on_message(SIGNAL, b"garbage")
    dut.on_message(SIGNAL, signal(0, 0)[:-2])
    dut.on_message(SIGNAL, wire.encode(msgs.low_cmd_t()))
    assert dut.counters.decode_errors == 3
    assert filtered_value(dut.step(0)) == 0.0  # nothing valid arrived: output held
    assert dut.node.fallback == "hold"


def test_nan_input_is_counted_and_never_reaches_the_node() -> None:
    dut = make()
    dut.on_message(SIGNAL, signal(0, 0, math.nan))
    assert dut.counters.nonfinite == 1
    assert math.isfinite(filtered_value(dut.step(0)))


def test_stale_input_is_counted_and_hidden() -> None:
    dut = make()
    dut.on_message(SIGNAL, signal(0, 0, 1.0))
    out = dut.step(to_utime(1.0))  # 1 s later, max age 0.05 s
    assert filtered_value(out) == 0.0
    assert dut.counters.stale == 1
    assert dut.node.fallback == "hold"


def test_exception_in_step_uses_safe_output_and_loop_survives() -> None:
    dut = make()
    dut.on_message(SIGNAL, signal(0, 0, 1.0))
    dut.step(0)
    dut.on_message(SIGNAL, signal(10_000, 1, 1.0, p2=5e3))  # plausible, but makes ToyFilter.step raise
    out = dut.step(10_000)
    assert dut.counters.exceptions == 1
    assert filtered_value(out) == 0.5  # safe output: held value
    dut.on_message(SIGNAL, signal(20_000, 2, 1.0))
    assert filtered_value(dut.step(20_000)) == 0.75  # and it carries on


def test_sequence_gaps_count_lost_messages() -> None:
    dut = make()
    for seq in (0, 1, 5, 6, 10):
        dut.on_message(SIGNAL, signal(seq * 10_000, seq))
    assert dut.counters.seq_gaps == 6


def test_selection_uses_newest_message_not_later_than_step_time() -> None:
    dut = make()
    dut.on_message(SIGNAL, signal(0, 0, 1.0))
    dut.on_message(SIGNAL, signal(20_000, 1, 100.0))  # from the future relative to t=10 ms
    assert filtered_value(dut.step(10_000)) == 0.5


def test_lockstep_missing_reports_the_input_until_its_tick_arrives() -> None:
    dut = make()
    assert dut.missing(10_000) == [SIGNAL]
    dut.on_message(SIGNAL, signal(10_000, 0))
    assert dut.missing(10_000) == []


def test_a_delayed_input_waits_for_and_uses_the_producer_tick_one_delay_back() -> None:
    node = ToyFilter(FilterParams(alpha=1.0))
    node.inputs = (Input(SIGNAL, 0.05, period_s=0.01, delay_s=0.01),)
    dut = NodeDriver(node)
    dut.on_message(SIGNAL, signal(0, 0, 1.0))
    assert dut.missing(15_000) == []  # needs the tick at or before 5 ms: the one at 0
    assert dut.missing(20_000) == [SIGNAL]  # needs the tick at 10 ms
    dut.on_message(SIGNAL, signal(10_000, 1, 2.0))
    dut.on_message(SIGNAL, signal(20_000, 2, 3.0))  # this step's own tick: not used
    assert dut.missing(20_000) == []
    assert filtered_value(dut.step(20_000)) == 2.0


def test_status_message_carries_counters() -> None:
    dut = make()
    dut.on_message(SIGNAL, b"x")
    dut.step(0)
    s = dut.status_message(0, 1, [0.1, 0.2], 100.0)
    assert s.decode_errors == 1 and s.steps == 1 and s.process == "toy_filter"
    assert msgs.node_status_t.decode(s.encode()).step_p99_ms > 0
