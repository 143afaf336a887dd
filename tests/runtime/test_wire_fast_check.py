"""The fast float check of every decode agrees with the field-by-field walk it stands in for."""

import math

import pytest

from cabletow.runtime import wire

TYPES = sorted(wire.registry().values(), key=lambda t: t.name)


def _float_paths(msg, cls, prefix=()):
    """Paths (field, index, ...) to every float of ``msg``, one element per array level."""
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        value = getattr(msg, name)
        if tname in ("double", "float"):
            path = prefix + (name,)
            for _ in dims or ():
                if not value:
                    break
                value, path = value[0], path + (0,)
            else:
                yield path
        elif tname.startswith("cabletow.msgs."):
            item, path = value, prefix + (name,)
            for _ in dims or ():
                if not item:
                    break
                item, path = item[0], path + (0,)
            else:
                yield from _float_paths(item, type(item), path)


def _set(msg, path, value):
    obj = msg
    for step in path[:-1]:
        obj = obj[step] if isinstance(step, int) else getattr(obj, step)
    if isinstance(path[-1], int):
        obj[path[-1]] = value
    else:
        setattr(obj, path[-1], value)


def _walk_ok(msg, cls) -> bool:
    try:
        wire._walk_check(msg, cls)
    except wire.DecodeError:
        return False
    return True


@pytest.mark.parametrize("mt", TYPES, ids=lambda t: t.cls.__name__)
def test_fast_check_and_walk_agree_on_every_float(mt: wire.MessageType) -> None:
    msg = mt.cls()
    assert wire._fast_check(msg, mt.cls) and _walk_ok(msg, mt.cls)
    for path in _float_paths(msg, mt.cls):
        for bad in (math.nan, math.inf, -math.inf, 2 * wire.MAX_ABS_VALUE):
            m = mt.cls()
            _set(m, path, bad)
            assert not wire._fast_check(m, mt.cls), (path, bad)
            assert not _walk_ok(m, mt.cls), (path, bad)
        m = mt.cls()
        _set(m, path, wire.MAX_ABS_VALUE)
        assert wire._fast_check(m, mt.cls) and _walk_ok(m, mt.cls), path


def test_decode_gives_the_walks_reason_and_field() -> None:
    from cabletow import msgs

    m = msgs.base_state_t()
    m.quat = [1.0, 0.0, 0.0, 0.0]
    m.v = [0.0, math.nan, 0.0]
    with pytest.raises(wire.DecodeError, match="field v = nan") as exc:
        wire.decode(wire.encode(m), msgs.base_state_t)
    assert exc.value.reason is wire.Reject.NONFINITE
    m.v = [0.0, 0.0, 5e7]
    with pytest.raises(wire.DecodeError, match="field v") as exc:
        wire.decode(wire.encode(m), msgs.base_state_t)
    assert exc.value.reason is wire.Reject.OUT_OF_RANGE


def test_variable_arrays_are_checked_in_every_row() -> None:
    from cabletow import msgs

    cloud = msgs.point_cloud_t()
    cloud.n, cloud.points = 3, [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    assert wire._fast_check(cloud, msgs.point_cloud_t)
    cloud.points[2][1] = math.nan
    assert not wire._fast_check(cloud, msgs.point_cloud_t) and not _walk_ok(cloud, msgs.point_cloud_t)
    cloud.points[2][1], cloud.n = 0.0, -1
    assert not wire._fast_check(cloud, msgs.point_cloud_t) and not _walk_ok(cloud, msgs.point_cloud_t)
