"""Regression tests for the bugs the decoder fuzzer found (issue 8, item 3).

1. A payload cut inside its *last* string decoded as a valid message (the generated decoders
   read strings with ``buf.read(n)`` and never check the length): fault_event_t lost the end
   of ``detail`` silently. Same for a string length prefix pointing past the payload.
2. A negative array size (``n = -1``) decoded as a valid message with ``n == -1`` and empty
   arrays (``range(-1)`` is empty) for point clouds, trajectories, plans and ground truth; for
   ``double[n]`` arrays ``buf.read(-8)`` swallowed the rest of the payload.
3. ``decode(..., check_finite=False)`` skipped every check after the first NaN, sizes included.
4. Two valid messages with extreme ``seq`` (-2**63 then 2**63-1) add ~2**64 to ``seq_gaps``;
   encoding node_status_t then raised ``struct.error`` and killed the runner loop.
"""

from __future__ import annotations

import math
import struct

import lcm
import pytest

from cabletow import msgs
from tests.runtime.toy_nodes import SIGNAL, ToyFilter
from cabletow.runtime import wire
from cabletow.runtime.driver import INT64_MAX, NodeDriver
from cabletow.runtime.runner import LcmRunner


def _reason(data: bytes, cls: type, **kw) -> wire.Reject:
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(data, cls, **kw)
    return err.value.reason


def _fault_event() -> bytes:
    m = msgs.fault_event_t()
    m.spec, m.kind, m.process, m.detail = "kill:quadruped_mpc@8", "injected", "launcher", "hello world"
    return wire.encode(m)


@pytest.mark.parametrize("cut", [1, 2, 5, 11])
def test_payload_cut_inside_the_last_string_is_truncated(cut: int) -> None:
    data = _fault_event()
    assert wire.decode(data, msgs.fault_event_t).detail == "hello world"
    assert _reason(data[:-cut], msgs.fault_event_t) is wire.Reject.TRUNCATED


@pytest.mark.parametrize("length", [13, 2**31, 2**32 - 1])
def test_string_length_past_the_payload_is_truncated(length: int) -> None:
    data = _fault_event()
    off = len(data) - 4 - len(b"hello world") - 1 - 4  # length prefix of the last string (before crc)
    assert struct.unpack(">I", data[off:off + 4])[0] == 12
    bad = data[:off] + struct.pack(">I", length) + data[off + 4:]
    assert _reason(bad, msgs.fault_event_t) is wire.Reject.TRUNCATED


def _with_size(data: bytes, off: int, value: int) -> bytes:
    """A sender's bad size field, correctly sealed: the size check must catch it."""
    return wire.seal(data[:off] + struct.pack(">i", value) + data[off + 4:])


# (message, offset of its first array-size field in the encoding)
NEGATIVE_SIZE_CASES = {
    "point_cloud_t": (msgs.point_cloud_t(), 8 + 17 + 24),
    "predicted_trajectory_t": (msgs.predicted_trajectory_t(), 8 + 8 + 8 + 1 + 8 + 8),
    "quadruped_plan_t": (msgs.quadruped_plan_t(), 8 + 8 + 8 + 8 + 8),
    "ground_truth_t": (msgs.ground_truth_t(), 8 + 8 + 8),
    "obstacle_list_t": (msgs.obstacle_list_t(), 8 + 8 + 8),
}


@pytest.mark.parametrize("name", list(NEGATIVE_SIZE_CASES))
@pytest.mark.parametrize("value", [-1, -(2**31)])
def test_negative_array_size_is_rejected(name: str, value: int) -> None:
    msg, off = NEGATIVE_SIZE_CASES[name]
    data = wire.encode(msg)
    assert struct.unpack(">i", data[off:off + 4])[0] == 0
    bad = _with_size(data, off, value)
    assert _reason(bad, type(msg)) is wire.Reject.ARRAY_SIZE
    assert _reason(bad, type(msg), check_finite=False) is wire.Reject.ARRAY_SIZE


def test_ground_truth_negative_cable_count_is_rejected() -> None:
    data = wire.encode(msgs.ground_truth_t())
    off = 8 + 8 + 8 + 4  # n_cables follows n_bodies when there are no bodies
    assert _reason(_with_size(data, off, -1), msgs.ground_truth_t) is wire.Reject.ARRAY_SIZE


def test_check_finite_false_still_checks_array_sizes() -> None:
    cloud = msgs.point_cloud_t()
    cloud.origin = [math.nan, 0.0, 0.0]
    data = wire.encode(cloud)
    assert wire.decode(data, msgs.point_cloud_t, check_finite=False).n == 0  # NaN allowed ...
    bad = _with_size(data, 8 + 17 + 24, -1)
    assert _reason(bad, msgs.point_cloud_t) is wire.Reject.NONFINITE
    assert _reason(bad, msgs.point_cloud_t, check_finite=False) is wire.Reject.ARRAY_SIZE  # ... sizes not


def _signal(seq: int) -> bytes:
    m = msgs.odometry_pose_t()
    m.seq, m.quat = seq, [1.0, 0.0, 0.0, 0.0]
    return wire.encode(m)


def test_status_saturates_seq_gaps_instead_of_failing_to_encode() -> None:
    dut = NodeDriver(ToyFilter())
    for seq in (-(2**63), 2**63 - 1, -(2**63), 2**63 - 1):
        assert dut.on_message(SIGNAL, _signal(seq)) is not None
    assert dut.counters.seq_gaps > INT64_MAX  # the in-process counter keeps the exact sum
    status = wire.decode(wire.encode(dut.status_message(0, 1, [], 0.0)), msgs.node_status_t)
    assert status.seq_gaps == INT64_MAX


def test_runner_keeps_publishing_status_after_a_huge_seq_gap() -> None:
    dut = LcmRunner(ToyFilter(), lc=lcm.LCM("memq://"), lockstep=False, log=lambda s: None)
    got: list[bytes] = []
    dut.lc.subscribe("STATUS_TOY_FILTER", lambda c, d: got.append(d))
    for seq in (-(2**63), 2**63 - 1):
        dut.lc.publish(SIGNAL, _signal(seq))
    while dut.lc.handle_timeout(0) > 0:
        pass
    dut._step(1_000_000)  # steps and publishes its status: raised struct.error before the fix
    while dut.lc.handle_timeout(0) > 0:
        pass
    assert wire.decode(got[-1], msgs.node_status_t).seq_gaps == INT64_MAX
