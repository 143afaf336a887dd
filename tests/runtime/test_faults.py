"""Fault specs parse strictly; transport faults are deterministic and do what they say."""

import math

import pytest

from cabletow import msgs
from cabletow.runtime import faults, wire


def payload(seq: int) -> bytes:
    m = msgs.odometry_pose_t()
    m.utime, m.seq, m.quat, m.p = seq * 1000, seq, [1.0, 0, 0, 0], [1.0, 2.0, 3.0]
    return wire.encode(m)


@pytest.mark.parametrize("spec,kind,t0,t1", [
    ("kill:quadruped_mpc@8", "kill", 8, 8),
    ("stop:px4_link@20-20.6", "stop", 20, 20.6),
    ("drop:*:0.1@3-9", "drop", 3, 9),
    ("delay:BASE_STATE:20@1-4", "delay", 1, 4),
    ("corrupt:*:0.05@2-7", "corrupt", 2, 7),
    ("nan:LOW_STATE@5", "nan", 5, 5),
    ("mavlink-loss@10-10.4", "mavlink-loss", 10, 10.4),
    ("push:0,40,0:0.3@6", "push", 6, 6.3),
])
def test_specs_parse(spec, kind, t0, t1) -> None:
    f = faults.parse(spec)
    assert (f.kind, f.t0) == (kind, t0)
    assert f.t1 == pytest.approx(t1)


@pytest.mark.parametrize("spec", ["kill:x", "drop:*:2@1-2", "delay:X:5@3-1", "boom:1", "push:1,2:0.3@1"])
def test_bad_specs_are_rejected(spec) -> None:
    with pytest.raises(ValueError):
        faults.parse(spec)


def test_drop_fraction_and_determinism() -> None:
    dut = faults.TransportFaults([faults.parse("drop:*:0.3@0-10")], seed=7)
    kept = [bool(dut.apply("X", payload(i), 1.0)) for i in range(2000)]
    again = faults.TransportFaults([faults.parse("drop:*:0.3@0-10")], seed=7)
    assert kept == [bool(again.apply("X", payload(i), 1.0)) for i in range(2000)]
    assert 0.25 < 1 - sum(kept) / 2000 < 0.35
    assert all(dut.apply("X", payload(i), 11.0) for i in range(100))  # outside the window


def test_every_corrupted_payload_is_rejected() -> None:
    """Garbled bytes never reach a node: structure checks or the CRC catch every one, even
    the flips that leave a plausible message (what made the quadruped fall before the CRC)."""
    dut = faults.TransportFaults([faults.parse("corrupt:X:1.0@0-1")])
    reasons: dict[wire.Reject, int] = {}
    for i in range(500):
        (_, data), = dut.apply("X", payload(i), 0.5)
        assert data != payload(i)
        with pytest.raises(wire.DecodeError) as err:
            wire.decode(data, msgs.odometry_pose_t)
        reasons[err.value.reason] = reasons.get(err.value.reason, 0) + 1
    assert reasons.get(wire.Reject.CHECKSUM, 0) > 50


def test_delay_and_nan() -> None:
    dut = faults.TransportFaults([faults.parse("delay:X:20@0-1"), faults.parse("nan:Y@2")])
    (t, _), = dut.apply("X", payload(0), 0.5)
    assert t == pytest.approx(0.52)
    (_, data), = dut.apply("Y", payload(0), 2.05)
    m = wire.decode(data, msgs.odometry_pose_t, check_finite=False)
    assert all(math.isnan(v) for v in m.p)
    assert dut.delays(0.5, ["X", "Y"]) == {"X": pytest.approx(0.02)}


def test_env_round_trip() -> None:
    env = {faults.ENV: faults.to_env([faults.parse("drop:X:0.5@0-1"), faults.parse("kill:a@1")], seed=3)}
    dut = faults.TransportFaults.from_env(env)
    assert [f.kind for f in dut.faults] == ["drop"] and dut.seed == 3


def test_a_wildcard_delay_excuses_every_channel_it_holds_back() -> None:
    """`delay:*` holds back every input: a lockstep runner waits for each one's producer tick
    that much earlier (before, '*' matched no channel name and every tick waited out its
    time-out; then excusing them let slow nodes fall ever further behind)."""
    dut = faults.TransportFaults([faults.parse("delay:*:20@1-2"), faults.parse("delay:B:20@3-4")])
    assert dut.delays(1.5, ["A", "B"]) == {"A": 0.02, "B": 0.02}
    assert dut.delays(3.5, ["A", "B"]) == {"B": 0.02}
    assert dut.delays(2.5, ["A", "B"]) == {}
