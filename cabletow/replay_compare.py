"""Comparing a replayed message with the recorded one, within the declared float tolerance.

A golden log recorded on one machine is replayed on others: another CPU (AVX-512 or not),
another BLAS, another numpy or OSQP release. Floating-point results then differ in their last
bits, so a byte-for-byte comparison would fail for no change in behaviour. Here every message
is decoded and compared field by field:

- floats (LCM ``double``/``float`` and MAVLink ``float`` fields) within :data:`FLOAT_TOLERANCE`;
- integers, enums, booleans, strings, counts and array sizes exactly;
- the trailing ``crc`` not at all: it is a function of the bytes, so it differs whenever any
  float does.

The tolerance is tight enough that a 1 % change of one controller weight fails the replay
(``tests/replay/test_golden_replay.py`` shows both sides), and loose enough for rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterator

from cabletow import channels, msgs
from cabletow.runtime import wire


@dataclass(frozen=True)
class Tolerance:
    """|replayed - recorded| <= abs + rel * max(|replayed|, |recorded|)."""

    rel: float
    abs: float

    def allows(self, a: float, b: float) -> bool:
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        if math.isinf(a) or math.isinf(b):
            return a == b
        return abs(a - b) <= self.abs + self.rel * max(abs(a), abs(b))


FLOAT_TOLERANCE = Tolerance(rel=1e-7, abs=1e-9)
"""The one tolerance of the replay suite. Rounding between machines moves a 1.5 s golden run's
outputs by at most ~1e-10 relative (measured on two x86 CPUs, with and without AVX-512), and a
1 % change of one controller weight by more than 1e-4: this sits between the two."""

_NOT_COMPARED = frozenset({"crc"})


@dataclass(frozen=True)
class FieldDifference:
    path: str
    replayed: Any
    recorded: Any

    @property
    def size(self) -> str:
        """How far apart the two are: absolute and relative for numbers, else 'differs'."""
        a, b = self.replayed, self.recorded
        if isinstance(a, float) and isinstance(b, float) and math.isfinite(a) and math.isfinite(b):
            d = abs(a - b)
            scale = max(abs(a), abs(b))
            return f"|d| = {d:.3g}" + (f", rel {d / scale:.3g}" if scale > 0 else "")
        return "differs"

    def __str__(self) -> str:
        return f"  {self.path}: replayed {_short(self.replayed)} != recorded {_short(self.recorded)} ({self.size})"


def differences(replayed: bytes, recorded: bytes, channel: str,
                tol: Tolerance = FLOAT_TOLERANCE) -> list[FieldDifference]:
    """Every field in which two payloads of ``channel`` differ beyond ``tol``; [] if they agree."""
    if replayed == recorded:
        return []
    cls = channels.type_of(channel)
    try:
        a = wire.decode(replayed, cls, check_finite=False)
        b = wire.decode(recorded, cls, check_finite=False)
    except wire.DecodeError as exc:
        return [FieldDifference("<payload>", f"undecodable ({exc})", "")]
    out: list[FieldDifference] = []
    for name in cls.__slots__:
        if name in _NOT_COMPARED:
            continue
        va, vb = getattr(a, name), getattr(b, name)
        if cls is msgs.mavlink_frames_t and name == "data":
            out += _frame_differences(bytes(va), bytes(vb), tol)
        else:
            out += _value_differences(name, va, vb, tol)
    return out


def _value_differences(path: str, a: Any, b: Any, tol: Tolerance) -> Iterator[FieldDifference]:
    if hasattr(a, "__slots__"):  # a nested LCM struct
        for name in a.__slots__:
            yield from _value_differences(f"{path}.{name}", getattr(a, name), getattr(b, name), tol)
    elif isinstance(a, (list, tuple)):
        if len(a) != len(b):
            yield FieldDifference(f"{path} (size)", len(a), len(b))
            return
        bad = []
        for i, (x, y) in enumerate(zip(a, b)):
            if isinstance(x, (list, tuple)) or hasattr(x, "__slots__"):
                yield from _value_differences(f"{path}[{i}]", x, y, tol)
            elif not _scalar_equal(x, y, tol):
                bad.append(i)
        if bad:  # an array reports its worst element and how many are off
            worst = max(bad, key=lambda i: _distance(a[i], b[i]))
            more = f" (+{len(bad) - 1} more)" if len(bad) > 1 else ""
            yield FieldDifference(f"{path}[{worst}]{more}", a[worst], b[worst])
    elif not _scalar_equal(a, b, tol):
        yield FieldDifference(path, a, b)


def _scalar_equal(a: Any, b: Any, tol: Tolerance) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, bool) or isinstance(b, bool):
            return a is b
        return tol.allows(float(a), float(b))
    return type(a) is type(b) and a == b


def _distance(a: Any, b: Any) -> float:
    try:
        return abs(float(a) - float(b))
    except (TypeError, ValueError):
        return math.inf


def _frame_differences(a: bytes, b: bytes, tol: Tolerance) -> list[FieldDifference]:
    """MAVLink frames compared message by message: type and integers exact, floats within
    ``tol`` (the frame's own CRC and the header follow the payload and are not compared)."""
    from cabletow.quadrotor.px4_protocol import mavlink_codec, parse_frames

    fa, _ = parse_frames(mavlink_codec(0, 0), a)
    fb, _ = parse_frames(mavlink_codec(0, 0), b)
    if len(fa) != len(fb):
        return [FieldDifference("data (MAVLink frames)", len(fa), len(fb))]
    out: list[FieldDifference] = []
    for i, (ma, mb) in enumerate(zip(fa, fb)):
        da, db = ma.to_dict(), mb.to_dict()
        path = f"frame {i} {da.get('mavpackettype')}"
        if da.keys() != db.keys():
            out.append(FieldDifference(f"{path} (type)", da.get("mavpackettype"), db.get("mavpackettype")))
            continue
        for key in da:
            out += _value_differences(f"{path}.{key}", da[key], db[key], tol)
    return out


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) < 120 else s[:117] + "..."
