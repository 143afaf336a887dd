"""``log diff``: are two logs the same recording? Same channels and types, and the same message
payloads in the same order (log times are not compared); else where and how they first differ."""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import zip_longest

from cabletow.mcaplog.info import info
from cabletow.mcaplog.lcm_json import plain
from cabletow.mcaplog.reader import iter_lcm_messages
from cabletow.runtime import wire


@dataclass
class DiffResult:
    equal: bool
    a_count: int
    b_count: int
    index: int | None = None
    """Position (in log order) of the first differing message, if any."""
    message: str = ""

    def __bool__(self) -> bool:
        return self.equal


def diff(a: str | os.PathLike, b: str | os.PathLike, per_channel: bool = False) -> DiffResult:
    """Equal iff both logs hold the same channels and the same payloads in the same order.

    Order is log-time order over all channels (``per_channel=True``: each channel's own order,
    ignoring how channels interleave). Log times themselves are not compared.
    """
    ia, ib = info(a), info(b)
    ca, cb = ia["channels"], ib["channels"]
    na, nb = ia["messages"], ib["messages"]
    if set(ca) != set(cb):
        only_a = sorted(set(ca) - set(cb))
        only_b = sorted(set(cb) - set(ca))
        return DiffResult(False, na, nb, None,
                          f"channels differ: only in A {only_a}, only in B {only_b}")
    for topic in sorted(ca):
        if ca[topic]["type"] != cb[topic]["type"]:
            return DiffResult(False, na, nb, None,
                              f"channel {topic}: type {ca[topic]['type']} != {cb[topic]['type']}")
    if per_channel:
        for topic in sorted(ca):
            r = _diff_streams(iter_lcm_messages(a, [topic]), iter_lcm_messages(b, [topic]), na, nb)
            if not r.equal:
                return r
        return DiffResult(True, na, nb, None, f"equal: {na} messages")
    return _diff_streams(iter_lcm_messages(a), iter_lcm_messages(b), na, nb)


def _diff_streams(sa: Iterable, sb: Iterable, na: int, nb: int) -> DiffResult:
    n = 0
    for i, (ma, mb) in enumerate(zip_longest(sa, sb)):
        if ma is None or mb is None:
            which, other = ("A", "B") if ma is None else ("B", "A")
            extra = mb if ma is None else ma
            return DiffResult(False, na, nb, i,
                              f"message #{i}: {which} ended, {other} has more "
                              f"(next: {extra.channel} at {extra.log_time_ns} ns)")
        if ma.channel != mb.channel:
            return DiffResult(False, na, nb, i,
                              f"message #{i}: channel {ma.channel} (A) != {mb.channel} (B)")
        if ma.data != mb.data:
            return DiffResult(False, na, nb, i,
                              f"message #{i} on {ma.channel} (A t={ma.log_time_ns} ns, "
                              f"B t={mb.log_time_ns} ns): {_field_diff(ma.data, mb.data)}")
        n = i + 1
    return DiffResult(True, na, nb, None, f"equal: {n} messages")


def _field_diff(a: bytes, b: bytes) -> str:
    """The first differing field of two payloads of the same type, or the first byte."""
    try:
        ma, mb = wire.decode(a, check_finite=False), wire.decode(b, check_finite=False)
    except wire.DecodeError:
        ma = mb = None
    if ma is not None and mb is not None and type(ma) is type(mb):
        for name in type(ma).__slots__:
            va, vb = plain(getattr(ma, name)), plain(getattr(mb, name))
            if va != vb:
                return f"field {name}: {_short(va)} != {_short(vb)}"
    if len(a) != len(b):
        return f"length {len(a)} != {len(b)} bytes"
    i = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
    return f"byte {i}: 0x{a[i]:02x} != 0x{b[i]:02x}" if i < min(len(a), len(b)) else "payloads differ"


def _short(v: object, n: int = 120) -> str:
    s = repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."
