"""Strict decoding: every kind of bad payload is rejected with its reason, good ones pass."""

import math

import pytest

from cabletow import channels, msgs
from cabletow.runtime import wire


def sample_low_state() -> msgs.low_state_t:
    m = msgs.low_state_t()
    m.utime, m.seq = 123, 4
    m.imu_quat = [1.0, 0.0, 0.0, 0.0]
    m.q = [0.1 * i for i in range(12)]
    return m


def test_round_trip_every_registered_type() -> None:
    from cabletow.runtime import plausibility
    for mt in wire.registry().values():
        m = mt.cls()
        for field in plausibility.UNIT_QUATERNIONS.get(mt.cls.__name__, ()):
            setattr(m, field, [1.0, 0.0, 0.0, 0.0])  # a default message holds no rotation
        data = wire.encode(m)
        assert isinstance(wire.decode(data, mt.cls), mt.cls)
        assert wire.decode(data).__class__ is mt.cls  # lookup by fingerprint


@pytest.mark.parametrize("mutate,reason", [
    (lambda b: b[:-1], wire.Reject.TRUNCATED),
    (lambda b: b[:4], wire.Reject.TRUNCATED),
    (lambda b: b + b"\x00", wire.Reject.TRAILING),
    (lambda b: bytes(8) + b[8:], wire.Reject.FINGERPRINT),
])
def test_bad_payloads_are_rejected_with_reason(mutate, reason) -> None:
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(mutate(wire.encode(sample_low_state())), msgs.low_state_t)
    assert err.value.reason is reason


def test_wrong_type_on_channel_is_a_fingerprint_reject() -> None:
    data = wire.encode(msgs.low_cmd_t())
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(data, channels.type_of("LOW_STATE"))
    assert err.value.reason is wire.Reject.FINGERPRINT


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected(value) -> None:
    m = sample_low_state()
    m.dq[3] = value
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(wire.encode(m), msgs.low_state_t)
    assert err.value.reason is wire.Reject.NONFINITE
    assert not wire.is_finite(m)


def test_non_finite_inside_nested_struct_is_found() -> None:
    gt = msgs.ground_truth_t()
    body = msgs.body_pose_t()
    body.p = [0.0, math.nan, 0.0]
    gt.n_bodies, gt.bodies = 1, [body]
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(wire.encode(gt), msgs.ground_truth_t)
    assert err.value.reason is wire.Reject.NONFINITE


def test_variable_arrays_round_trip_and_oversized_count_is_truncated() -> None:
    cloud = msgs.point_cloud_t()
    cloud.n, cloud.points = 2, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    data = wire.encode(cloud)
    assert wire.decode(data, msgs.point_cloud_t).n == 2
    # claim 2**30 points in the size field: the decoder must fail fast, not allocate or hang
    idx = 8 + 8 + 8 + 1 + 24
    bad = data[:idx] + (2**30).to_bytes(4, "big") + data[idx + 4:]
    with pytest.raises(wire.DecodeError):
        wire.decode(bad, msgs.point_cloud_t)


def test_implausible_values_are_rejected_as_out_of_range() -> None:
    from cabletow import msgs
    m = msgs.base_state_t()
    m.quat = [1.0, 0.0, 0.0, 0.0]
    assert wire.decode(wire.encode(m), msgs.base_state_t)
    m.v = [3000.0, 0.0, 0.0]  # a flipped exponent byte
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(wire.encode(m), msgs.base_state_t)
    assert err.value.reason is wire.Reject.OUT_OF_RANGE and "field v" in str(err.value)
    m.v = [0.3, 0.0, 0.0]
    m.quat = [1.0, 0.0, 0.5, 0.0]  # not a rotation
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(wire.encode(m), msgs.base_state_t)
    assert err.value.reason is wire.Reject.OUT_OF_RANGE
    assert wire.decode(wire.encode(m), msgs.base_state_t, check_finite=False)  # replay/log tools read it
