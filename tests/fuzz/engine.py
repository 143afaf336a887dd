"""A seeded mutation engine for LCM payloads (no hypothesis: plain ``random.Random``, fast).

* :func:`build` makes a representative random instance of any message class (arrays of the
  requested size, nested structs, unicode strings, special-but-finite floats);
* :func:`layout` finds the byte offsets of every size field, string length prefix and
  double/float value of an encoded instance (walking the type like the generated encoder);
* :class:`Mutator` applies one of ~20 mutation operators and says what the strict decoder must
  do with the result: ``"any"`` (a valid message or a DecodeError), ``"accept"``, ``"reject"``
  or one specific :class:`~cabletow.runtime.wire.Reject` reason;
* :func:`assert_valid` is the oracle for every payload the decoder accepts.

Everything derives from one seed, so a failure prints (seed, index) and replays exactly.
"""

from __future__ import annotations

import math
import random
import struct
from dataclasses import dataclass, field

from cabletow import channels, msgs
from cabletow.runtime import plausibility, wire

INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "byte": (0, 255),
}
INT_SIZES = {"int8_t": 1, "byte": 1, "boolean": 1, "int16_t": 2, "int32_t": 4, "int64_t": 8}
INT_FORMATS = {"int8_t": ">b", "byte": ">B", "int16_t": ">h", "int32_t": ">i", "int64_t": ">q"}

FINITE_SPECIAL = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e-300, 123456.125,
                  wire.MAX_ABS_VALUE, -wire.MAX_ABS_VALUE]
"""Unusual but valid doubles (within wire.MAX_ABS_VALUE)."""
FLOAT32_SPECIAL = [0.0, -0.0, 1.401298464324817e-45, 9999999.0, -9999999.0]
OUT_OF_RANGE_DOUBLE = [1.7976931348623157e308, -1.7976931348623157e308, 123456789.125, 1.0000001e7]
"""Finite doubles no cabletow message carries: rejected as out_of_range."""
OUT_OF_RANGE_FLOAT = [3.4028234663852886e38, -3.4028234663852886e38, 1.1e7]
NONFINITE_DOUBLE = [
    struct.pack(">d", math.nan), struct.pack(">d", math.inf), struct.pack(">d", -math.inf),
    bytes.fromhex("7ff0000000000001"),  # signalling NaN
    bytes.fromhex("fff8000000000000"),  # negative quiet NaN
    bytes.fromhex("7fffffffffffffff"),  # NaN, all payload bits set
]
NONFINITE_FLOAT = [
    struct.pack(">f", math.nan), struct.pack(">f", math.inf), struct.pack(">f", -math.inf),
    bytes.fromhex("7f800001"), bytes.fromhex("ffffffff"),
]
INTERESTING_32 = [0, 1, -1, -2, 2, 255, 256, 2**16, 2**24, 2**30, 2**31 - 1, -(2**31),
                  wire.MAX_ARRAY_LEN, wire.MAX_ARRAY_LEN + 1]
INTERESTING_U32 = [0, 1, 2, 2**31 - 1, 2**31, 2**32 - 1, 2**24]
STRINGS = ["", "a", "quadruped_mpc", "kill:quadruped_mpc@8", "ümlaut ✓ 机器人 🚁", "*",
           "x" * 200, "name with\ttab and \"quotes\"", "weights.position"]


# -- building samples ----------------------------------------------------------------------

def class_of(tname: str) -> type:
    return getattr(msgs, tname.rsplit(".", 1)[1])


def size_fields(cls: type) -> set[str]:
    return {d for dims in cls.__dimensions__ if dims for d in dims if isinstance(d, str)}


def _scalar(tname: str, rnd: random.Random, size: int):
    if tname == "double":
        r = rnd.random()
        if r < 0.1:
            return rnd.choice(FINITE_SPECIAL)
        return rnd.gauss(0.0, 1.0) * 10.0 ** rnd.uniform(-3, 3)
    if tname == "float":
        if rnd.random() < 0.1:
            return rnd.choice(FLOAT32_SPECIAL)
        return struct.unpack(">f", struct.pack(">f", rnd.gauss(0.0, 10.0)))[0]
    if tname == "boolean":
        return rnd.random() < 0.5
    if tname in INT_RANGES:
        lo, hi = INT_RANGES[tname]
        return rnd.randint(lo, hi) if rnd.random() < 0.3 else rnd.randint(max(lo, -1000), min(hi, 10**6))
    if tname == "string":
        s = rnd.choice(STRINGS)
        return s if rnd.random() < 0.8 else "".join(chr(rnd.randint(32, 0x2FFF)) for _ in range(rnd.randint(0, 40)))
    if tname.startswith("cabletow.msgs."):
        return build(class_of(tname), rnd, min(size, 3))
    raise AssertionError(f"unknown LCM type {tname}")


def _array(shape: list[int], tname: str, rnd: random.Random, size: int):
    if len(shape) == 1:
        return [_scalar(tname, rnd, size) for _ in range(shape[0])]
    return [_array(shape[1:], tname, rnd, size) for _ in range(shape[0])]


def _make_plausible(m) -> None:
    """Bring a random message inside cabletow.runtime.plausibility's bounds (a valid sample)."""
    name = type(m).__name__
    for field in plausibility.UNIT_QUATERNIONS.get(name, ()):
        q = getattr(m, field)
        norm = math.sqrt(sum(x * x for x in q))
        setattr(m, field, [x / norm for x in q] if norm > 1e-6 else [1.0, 0.0, 0.0, 0.0])
    for field, (lo, hi) in plausibility.BOUNDS.get(name, {}).items():
        setattr(m, field, _clip(getattr(m, field), lo, hi))


def _clip(value, lo: float, hi: float):
    if isinstance(value, list):
        return [_clip(v, lo, hi) for v in value]
    return min(max(value, lo), hi)


def build(cls: type, rnd: random.Random, size: int):
    """A random (plausible) instance of ``cls``; every variable-length array gets ``size`` (or
    fewer) rows."""
    m = _build(cls, rnd, size)
    _make_plausible(m)
    return m


def _build(cls: type, rnd: random.Random, size: int):
    m = cls()
    sizes = {f: size if rnd.random() < 0.7 else rnd.randint(0, size) for f in size_fields(cls)}
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        if name in sizes:
            setattr(m, name, sizes[name])
        elif dims is None:
            setattr(m, name, _scalar(tname, rnd, size))
        else:
            shape = [sizes[d] if isinstance(d, str) else d for d in dims]
            setattr(m, name, _array(shape, tname, rnd, size))
    return m


MAX_ROWS = {"point_cloud_t": 600, "quadruped_plan_t": 16, "ground_truth_t": 6}
"""Largest variable-array size per type in the sample pool (default 24)."""


def sample_pool(seed: int, per_type: int = 6) -> dict[type, list[bytes]]:
    """``per_type`` encoded samples of every registered type, sizes 0, 1, 2 ... MAX_ROWS."""
    rnd = random.Random(f"pool-{seed}")
    pool: dict[type, list[bytes]] = {}
    for mt in sorted(wire.registry().values(), key=lambda t: t.name):
        top = MAX_ROWS.get(mt.cls.__name__, 24)
        sizes = [0, 1, 2, top // 4 + 1, top // 2 + 1, top][:per_type]
        pool[mt.cls] = [wire.encode(build(mt.cls, rnd, s)) for s in sizes]
    return pool


# -- layout of an encoded payload ----------------------------------------------------------

@dataclass
class Layout:
    sizes: list[tuple[int, int]] = field(default_factory=list)
    """(offset, value) of every int32 array-size field."""
    strlens: list[tuple[int, int]] = field(default_factory=list)
    """(offset, value) of every string length prefix (uint32, counts the NUL)."""
    doubles: list[int] = field(default_factory=list)
    floats: list[int] = field(default_factory=list)
    length: int = 0


def _walk(msg, cls: type, off: int, lay: Layout) -> int:
    sizers = size_fields(cls)
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        value = getattr(msg, name)
        items = [value] if dims is None else list(_flatten(value, len(dims)))
        for item in items:
            if tname == "double":
                lay.doubles.append(off)
                off += 8
            elif tname == "float":
                lay.floats.append(off)
                off += 4
            elif tname == "string":
                n = len(item.encode("utf-8")) + 1
                lay.strlens.append((off, n))
                off += 4 + n
            elif tname.startswith("cabletow.msgs."):
                off = _walk(item, class_of(tname), off, lay)
            else:
                if name in sizers:
                    lay.sizes.append((off, int(item)))
                off += INT_SIZES[tname]
    return off


def _flatten(value, depth: int):
    if depth == 1:
        yield from value
    else:
        for row in value:
            yield from _flatten(row, depth - 1)


def layout(data: bytes, cls: type) -> Layout:
    """Offsets in ``data`` (a valid encoding of ``cls``, fingerprint included)."""
    lay = Layout()
    lay.length = _walk(wire.decode(data, cls, check_finite=False), cls, 8, lay)
    return lay


# -- the oracle ----------------------------------------------------------------------------

def assert_valid(msg, cls: type, finite: bool = True) -> None:
    """What "a valid message" means for anything ``wire.decode`` returns.

    ``finite=False``: the oracle for ``decode(..., check_finite=False)`` (NaN/inf allowed).
    """
    assert type(msg) is cls, (type(msg), cls)
    if finite:
        assert wire.is_finite(msg)
    _check_structure(msg, cls, finite)
    again = wire.decode(wire.encode(msg), cls, check_finite=finite)  # re-encodes, and that decodes
    assert type(again) is cls


def _check_structure(msg, cls: type, finite: bool) -> None:
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        value = getattr(msg, name)
        if dims is None:
            _check_value(value, tname, finite)
            continue
        _check_shape(value, dims, msg, tname, name, finite)


def _check_shape(value, dims, msg, tname, name, finite) -> None:
    d = dims[0]
    want = getattr(msg, d) if isinstance(d, str) else d
    assert 0 <= want <= wire.MAX_ARRAY_LEN, (name, want)
    assert len(value) == want, (name, len(value), want)
    for item in value:
        if len(dims) > 1:
            _check_shape(item, dims[1:], msg, tname, name, finite)
        else:
            _check_value(item, tname, finite)


def _check_value(value, tname: str, finite: bool) -> None:
    if tname in ("double", "float"):
        assert isinstance(value, float) and (math.isfinite(value) or not finite)
    elif tname == "boolean":
        assert isinstance(value, bool)
    elif tname in INT_RANGES:
        lo, hi = INT_RANGES[tname]
        assert isinstance(value, int) and lo <= value <= hi
    elif tname == "string":
        assert isinstance(value, str)
    else:
        _check_structure(value, class_of(tname), finite)


# -- mutation ------------------------------------------------------------------------------

ANY, ACCEPT, REJECT = "any", "accept", "reject"


@dataclass
class Mutant:
    data: bytes
    op: str
    expect: object
    """ANY, ACCEPT, REJECT or the one wire.Reject the typed decode must give."""


class Mutator:
    """Seeded payload mutations; ``mutate(data, cls)`` returns a :class:`Mutant`."""

    OPS = {  # name: weight
        "bitflip": 12, "byteset": 8, "interesting": 6, "truncate": 8, "trailing": 5,
        "insert": 5, "delete": 5, "duplicate": 3, "size_field": 10, "strlen": 6,
        "nonfinite": 8, "finite_special": 3, "out_of_range": 3, "fingerprint": 5, "wrong_type": 3, "splice": 4,
        "random_body": 3, "havoc": 10, "valid": 2,
    }
    HAVOC_OPS = ("bitflip", "byteset", "interesting", "truncate", "trailing", "insert", "delete",
                 "duplicate", "size_field", "strlen", "nonfinite", "splice")

    def __init__(self, rnd: random.Random, pool: dict[type, list[bytes]]):
        self.rnd = rnd
        self.pool = pool
        self._layouts: dict[bytes, Layout] = {}
        self._names = list(self.OPS)
        self._weights = [self.OPS[n] for n in self._names]
        self._fingerprints = [mt.fingerprint for mt in wire.registry().values()]
        self._all = [d for samples in pool.values() for d in samples]

    def layout(self, data: bytes, cls: type) -> Layout:
        lay = self._layouts.get(data)
        if lay is None:
            lay = self._layouts[data] = layout(data, cls)
        return lay

    def pick(self, cls: type) -> bytes:
        return self.rnd.choice(self.pool[cls])

    def mutate(self, data: bytes, cls: type, op: str | None = None) -> Mutant:
        op = op or self.rnd.choices(self._names, self._weights)[0]
        if op == "havoc":
            b = data
            for _ in range(self.rnd.randint(2, 5)):
                b = self._apply(self.rnd.choice(self.HAVOC_OPS), b, cls, data).data
            return Mutant(b, op, ANY)
        return self._apply(op, data, cls, data)

    # every operator gets the current bytes ``b`` and the valid sample ``orig`` it came from
    def _apply(self, op: str, b: bytes, cls: type, orig: bytes) -> Mutant:  # noqa: C901
        rnd = self.rnd
        n = len(b)
        if op == "valid":
            return Mutant(b, op, ACCEPT if b is orig else ANY)
        if op == "bitflip":
            a = bytearray(b)
            for _ in range(rnd.randint(1, 8)):
                if a:
                    i = rnd.randrange(len(a))
                    a[i] ^= 1 << rnd.randrange(8)
            return Mutant(bytes(a), op, ANY)
        if op == "byteset":
            a = bytearray(b)
            for _ in range(rnd.randint(1, 4)):
                if a:
                    a[rnd.randrange(len(a))] = rnd.randrange(256)
            return Mutant(bytes(a), op, ANY)
        if op == "interesting":
            w = rnd.choice((1, 2, 4, 8))
            if n < w:
                return Mutant(b, op, ANY)
            i = rnd.randrange(n - w + 1)
            val = rnd.choice((b"\x00" * w, b"\xff" * w, b"\x7f" + b"\xff" * (w - 1),
                              b"\x80" + b"\x00" * (w - 1)))
            return Mutant(b[:i] + val + b[i + w:], op, ANY)
        if op == "truncate":
            cut = rnd.randrange(n) if n else 0
            return Mutant(b[:cut], op, wire.Reject.TRUNCATED if b is orig else ANY)
        if op == "trailing":
            extra = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 64)))
            return Mutant(b + extra, op, wire.Reject.TRAILING if b is orig else ANY)
        if op == "insert":
            i = rnd.randint(min(8, n), n)
            extra = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 16)))
            return Mutant(b[:i] + extra + b[i:], op, ANY)
        if op == "delete":
            if n <= 8:
                return Mutant(b, op, ANY)
            i = rnd.randrange(8, n)
            j = min(n, i + rnd.randint(1, 32))
            return Mutant(b[:i] + b[j:], op, ANY)
        if op == "duplicate":
            if n <= 8:
                return Mutant(b, op, ANY)
            i = rnd.randrange(8, n)
            j = min(n, i + rnd.randint(1, 64))
            return Mutant(b[:j] + b[i:j] + b[j:], op, ANY)
        if op in ("size_field", "strlen", "nonfinite", "finite_special", "out_of_range"):
            return self._field_op(op, b, cls, orig)
        if op == "fingerprint":
            how = rnd.randrange(3)
            if how == 0:
                fp = rnd.choice(self._fingerprints)
            elif how == 1:
                fp = bytes(rnd.randrange(256) for _ in range(8))
            else:
                a = bytearray(b[:8].ljust(8, b"\x00"))
                a[rnd.randrange(8)] ^= 1 << rnd.randrange(8)
                fp = bytes(a)
            out = fp + b[8:]
            if b is not orig:
                return Mutant(out, op, ANY)
            own = cls._get_packed_fingerprint()
            return Mutant(out, op, ACCEPT if fp == own else wire.Reject.FINGERPRINT)
        if op == "wrong_type":
            other = rnd.choice(self._all)
            same = other[:8] == cls._get_packed_fingerprint()
            return Mutant(other, op, ANY if same else wire.Reject.FINGERPRINT)
        if op == "splice":
            other = rnd.choice(self._all)
            i = rnd.randint(0, n)
            j = rnd.randint(0, len(other))
            return Mutant(b[:i] + other[j:], op, ANY)
        if op == "random_body":
            body = bytes(rnd.randrange(256) for _ in range(rnd.randint(0, 256)))
            return Mutant(cls._get_packed_fingerprint() + body, op, ANY)
        raise AssertionError(op)

    @staticmethod
    def _sender(a: bytearray, cls: type) -> bytes:
        """A field op plays a sender that encodes a bad value correctly, CRC included, so the
        checks behind the CRC (sizes, finiteness, ranges) are what must catch it."""
        return wire.seal(bytes(a)) if wire.sealed(cls) else bytes(a)

    def _field_op(self, op: str, b: bytes, cls: type, orig: bytes) -> Mutant:
        rnd = self.rnd
        lay = self.layout(orig, cls)
        fresh = b is orig
        if len(b) != len(orig):  # an earlier havoc step moved things: offsets are guesses now
            fresh = False
        a = bytearray(b)
        if op == "size_field":
            if not lay.sizes:
                return self._apply("bitflip", b, cls, orig)
            off, old = rnd.choice(lay.sizes)
            new = rnd.choice(INTERESTING_32 + [old + 1, old - 1, old * 2, rnd.randint(-(2**31), 2**31 - 1)])
            new = max(-(2**31), min(2**31 - 1, new))
            a[off:off + 4] = struct.pack(">i", new)
            if not fresh or new == old:
                return Mutant(self._sender(a, cls), op, ANY)
            # negative: rejected (array_size or the parse fails); more rows than bytes: truncated
            return Mutant(self._sender(a, cls), op, REJECT if new < 0 or new > len(b) else ANY)
        if op == "strlen":
            if not lay.strlens:
                return self._apply("bitflip", b, cls, orig)
            off, old = rnd.choice(lay.strlens)
            new = rnd.choice(INTERESTING_U32 + [old + 1, max(0, old - 1), rnd.randrange(2**32)])
            a[off:off + 4] = struct.pack(">I", new)
            if not fresh or new == old:
                return Mutant(self._sender(a, cls), op, ANY)
            return Mutant(self._sender(a, cls), op, wire.Reject.TRUNCATED if off + 4 + new > len(b) else ANY)
        if op == "nonfinite":
            slots = [(o, 8) for o in lay.doubles] + [(o, 4) for o in lay.floats]
            if not slots:
                return self._apply("bitflip", b, cls, orig)
            for _ in range(rnd.randint(1, 3)):
                off, w = rnd.choice(slots)
                a[off:off + w] = rnd.choice(NONFINITE_DOUBLE if w == 8 else NONFINITE_FLOAT)
            return Mutant(self._sender(a, cls), op, wire.Reject.NONFINITE if fresh else ANY)
        if op == "finite_special":
            slots = [(o, 8) for o in lay.doubles] + [(o, 4) for o in lay.floats]
            if not slots:
                return Mutant(b, op, ACCEPT if fresh else ANY)
            for _ in range(rnd.randint(1, 4)):
                off, w = rnd.choice(slots)
                if w == 8:
                    a[off:off + 8] = struct.pack(">d", rnd.choice(FINITE_SPECIAL))
                else:
                    a[off:off + 4] = struct.pack(">f", rnd.choice(FLOAT32_SPECIAL))
            constrained = cls.__name__ in plausibility.BOUNDS or cls.__name__ in plausibility.UNIT_QUATERNIONS
            return Mutant(self._sender(a, cls), op, ACCEPT if fresh and not constrained else ANY)
        if op == "out_of_range":
            slots = [(o, 8) for o in lay.doubles] + [(o, 4) for o in lay.floats]
            if not slots:
                return self._apply("bitflip", b, cls, orig)
            off, w = rnd.choice(slots)
            if w == 8:
                a[off:off + 8] = struct.pack(">d", rnd.choice(OUT_OF_RANGE_DOUBLE))
            else:
                a[off:off + 4] = struct.pack(">f", rnd.choice(OUT_OF_RANGE_FLOAT))
            return Mutant(self._sender(a, cls), op, wire.Reject.OUT_OF_RANGE if fresh else ANY)
        raise AssertionError(op)


# -- channels ------------------------------------------------------------------------------

STATUS_PEER = channels.status_channel("fuzz_peer")


def every_channel() -> list[str]:
    """Every product channel plus one status channel: the fuzz node's inputs."""
    return [*channels.CHANNELS, STATUS_PEER]
