"""Message types on the wire: registry, strict decoding and finiteness checks.

Every byte string that arrives from LCM, a log or a fuzzer goes through :func:`decode`, which
rejects (with a typed reason, never a crash) wrong fingerprints, truncated messages, trailing
garbage, out-of-range array sizes, a wrong checksum and non-finite numbers.

Every message type published on its own ends with ``int32_t crc``: a CRC-32 of all the bytes
before it (fingerprint included), as Unitree's LowCmd/LowState and every MAVLink frame carry
one. LCM itself has none, and a payload garbled on the way (the UDP checksum is recomputed by
whatever re-sends it, and is optional on IPv4) mostly still decodes to plausible numbers; the
CRC turns such a payload into a counted rejection. Publishers encode with :func:`encode`.
"""

from __future__ import annotations

import enum
import functools
import io
import itertools
import math
import pathlib
import struct
import zlib
from dataclasses import dataclass

from cabletow import msgs
from cabletow.runtime import plausibility

SOURCES_DIR = pathlib.Path(msgs.__file__).resolve().parent / "lcm"

MAX_ARRAY_LEN = 200_000
"""Largest variable-length array any message may carry [elements] (point clouds)."""


class Reject(enum.Enum):
    """Why a payload was dropped; each reason has its own counter in node status."""

    FINGERPRINT = "fingerprint"
    TRUNCATED = "truncated"
    TRAILING = "trailing"
    ARRAY_SIZE = "array_size"
    NONFINITE = "nonfinite"
    OUT_OF_RANGE = "out_of_range"
    MALFORMED = "malformed"
    CHECKSUM = "checksum"


class DecodeError(ValueError):
    def __init__(self, reason: Reject, detail: str):
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class MessageType:
    cls: type
    name: str
    """Full LCM type name, e.g. ``cabletow.msgs.low_state_t`` (MCAP schema name)."""
    fingerprint: bytes
    source: str
    """The ``.lcm`` definition (MCAP schema data)."""


def _type_classes() -> list[type]:
    out = []
    for attr in dir(msgs):
        obj = getattr(msgs, attr)
        if isinstance(obj, type) and hasattr(obj, "_get_packed_fingerprint"):
            out.append(obj)
    return out


@functools.cache
def registry() -> dict[str, MessageType]:
    """All message types by full name."""
    out: dict[str, MessageType] = {}
    for cls in _type_classes():
        short = cls.__name__
        name = f"cabletow.msgs.{short}"
        src = (SOURCES_DIR / f"{short}.lcm").read_text()
        out[name] = MessageType(cls, name, cls._get_packed_fingerprint(), src)
    return out


@functools.cache
def by_fingerprint() -> dict[bytes, MessageType]:
    return {t.fingerprint: t for t in registry().values()}


CRC_FIELD = "crc"
"""Name of the last field of every sealed type (see the module docstring)."""
_CRC = struct.Struct(">I")


def sealed(cls: type) -> bool:
    """True when ``cls`` ends with the ``int32_t crc`` field (every top-level message type)."""
    return bool(cls.__slots__) and cls.__slots__[-1] == CRC_FIELD and cls.__typenames__[-1] == "int32_t"


def encode(msg: object) -> bytes:
    """LCM-encode ``msg`` and set its trailing ``crc`` (the one way publishers encode)."""
    data = msg.encode()  # type: ignore[attr-defined]
    return seal(data) if sealed(type(msg)) else data


def seal(data: bytes) -> bytes:
    """``data`` (an encoded sealed message) with its last four bytes set to the CRC-32 of the
    rest. Also what a test uses to play a sender that encodes bad values correctly."""
    out = bytearray(data)
    if len(out) >= _CRC.size:
        _CRC.pack_into(out, len(out) - _CRC.size, zlib.crc32(memoryview(out)[:-_CRC.size]))
    return bytes(out)


def checksum_ok(data: bytes) -> bool:
    """True when the last four bytes of ``data`` are the CRC-32 of the rest."""
    return len(data) >= _CRC.size and \
        _CRC.unpack_from(data, len(data) - _CRC.size)[0] == zlib.crc32(memoryview(data)[:-_CRC.size])


_UTIME = struct.Struct(">q")


def stamp_of(data: bytes, cls: type) -> int | None:
    """The ``utime`` [us] of an encoded ``cls`` message, read without decoding it (every
    top-level type starts with ``int64_t utime``); None if ``data`` is not one."""
    if len(data) < 16 or bytes(data[:8]) != cls._get_packed_fingerprint() or cls.__slots__[0] != "utime":
        return None
    return _UTIME.unpack_from(data, 8)[0]


def message_type(cls: type) -> MessageType:
    return registry()[f"cabletow.msgs.{cls.__name__}"]


def _walk_check(msg: object, cls: type, finite: bool = True) -> None:
    """Recursively check array sizes and (``finite``) finiteness of every float field."""
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        value = getattr(msg, name)
        if dims is not None:
            for dim in dims:
                # a negative size field decodes to an empty array (range(-1)): reject it
                if isinstance(dim, str) and not 0 <= getattr(msg, dim) <= MAX_ARRAY_LEN:
                    raise DecodeError(Reject.ARRAY_SIZE, f"field {name}: {dim} = {getattr(msg, dim)}")
            _check_array(value, tname, dims, name, finite)
        else:
            _check_scalar(value, tname, name, finite)


MAX_ABS_VALUE = 1e7
"""No float field of any cabletow message is larger in magnitude (positions, forces, gains,
times are all far below): a larger one is a garbled exponent, rejected as ``out_of_range``."""


def _check_scalar(value: object, tname: str, name: str, finite: bool = True) -> None:
    if tname in ("double", "float"):
        if finite and not math.isfinite(value):  # type: ignore[arg-type]
            raise DecodeError(Reject.NONFINITE, f"field {name} = {value}")
        if finite and abs(value) > MAX_ABS_VALUE:  # type: ignore[arg-type]
            raise DecodeError(Reject.OUT_OF_RANGE, f"field {name} = {value}")
    elif tname.startswith("cabletow.msgs."):
        _walk_check(value, type(value), finite)


def _check_array(value: object, tname: str, dims: list, name: str, finite: bool = True) -> None:
    if isinstance(value, (bytes, bytearray)):
        return
    seq = list(value)  # type: ignore[call-overload]
    if len(seq) > MAX_ARRAY_LEN:
        raise DecodeError(Reject.ARRAY_SIZE, f"field {name} has {len(seq)} elements")
    if len(dims) > 1:
        for item in seq:
            _check_array(item, tname, dims[1:], name, finite)
        return
    for item in seq:
        _check_scalar(item, tname, name, finite)


def _flatten(value: object, depth: int) -> list:
    """The elements of a ``depth``-dimensional array field, as one list."""
    items = list(value)  # type: ignore[call-overload]
    for _ in range(depth - 1):
        items = list(itertools.chain.from_iterable(items))
    return items


@functools.cache
def _check_plan(cls: type) -> tuple[tuple[str, ...], tuple[tuple[str, bool, int], ...]]:
    """What :func:`_fast_check` reads of ``cls``: its array-size fields, and each float or struct
    field as (name, is_struct, number of dimensions)."""
    sizes: list[str] = []
    fields: list[tuple[str, bool, int]] = []
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        sizes += [d for d in dims or () if isinstance(d, str)]
        if tname in ("double", "float") or tname.startswith("cabletow.msgs."):
            fields.append((name, tname.startswith("cabletow.msgs."), len(dims or ())))
    return tuple(sizes), tuple(fields)


def _collect_floats(msg: object, cls: type, out: list) -> bool:
    """Append every float of ``msg`` (recursively) to ``out``; False when an array-size field
    is out of range."""
    sizes, fields = _check_plan(cls)
    for dim in sizes:
        if not 0 <= getattr(msg, dim) <= MAX_ARRAY_LEN:
            return False
    for name, is_struct, depth in fields:
        value = getattr(msg, name)
        if not is_struct:
            if depth == 0:
                out.append(value)
            elif depth == 1:
                out.extend(value)
            else:
                out.extend(_flatten(value, depth))
            continue
        for item in ([value] if depth == 0 else _flatten(value, depth)):
            if not _collect_floats(item, type(item), out):
                return False
    return True


def _fast_check(msg: object, cls: type, finite: bool = True) -> bool:
    """True when :func:`_walk_check` would pass ``msg``, decided with C loops over all its floats
    at once (a sum is finite only when every term is: no term is large enough to overflow it).
    False says only that the walk must run to find the reason."""
    floats: list = []
    if not _collect_floats(msg, cls, floats):
        return False
    if not finite or not floats:
        return True
    return math.isfinite(sum(floats)) and max(map(abs, floats)) <= MAX_ABS_VALUE


class _ExactReader(io.BytesIO):
    """``BytesIO`` whose ``read(n)`` returns exactly ``n`` bytes or raises.

    The generated decoders read strings with ``buf.read(length)`` and never check the result,
    so a payload cut inside its last string decoded "successfully"; a negative array size made
    ``buf.read(-8)`` swallow the rest of the payload.
    """

    _read = io.BytesIO.read

    def read(self, n: int | None = -1) -> bytes:
        if n is None or n < 0:
            raise DecodeError(Reject.ARRAY_SIZE, f"negative read size {n}")
        out = self._read(n)
        if len(out) != n:
            raise DecodeError(Reject.TRUNCATED, f"wanted {n} bytes, {len(out)} left")
        return out


@functools.cache
def _needs_exact_reader(cls: type) -> bool:
    """True when ``cls`` (recursively) has a string or a variable-size array: the fields whose
    generated decoders trust ``buf.read``. The others read through ``struct.unpack``, which
    raises on a short read by itself."""
    for tname, dims in zip(cls.__typenames__, cls.__dimensions__):
        if tname == "string" or any(isinstance(d, str) for d in dims or ()):
            return True
        if tname.startswith("cabletow.msgs.") and _needs_exact_reader(getattr(msgs, tname.rsplit(".", 1)[1])):
            return True
    return False


def decode(data: bytes, expected: type | None = None, check_finite: bool = True) -> object:
    """Decode ``data`` strictly.

    ``expected``: the message class the channel carries (fingerprint must match); ``None``
    looks the type up by fingerprint. Raises :class:`DecodeError` with a :class:`Reject` reason.
    """
    if len(data) < 8:
        raise DecodeError(Reject.TRUNCATED, f"{len(data)} bytes, no fingerprint")
    fp = bytes(data[:8])
    if expected is None:
        mt = by_fingerprint().get(fp)
        if mt is None:
            raise DecodeError(Reject.FINGERPRINT, f"unknown fingerprint {fp.hex()}")
        cls = mt.cls
    else:
        cls = expected
        if fp != cls._get_packed_fingerprint():
            raise DecodeError(Reject.FINGERPRINT, f"not a {cls.__name__} ({fp.hex()})")
    buf = _ExactReader(data) if _needs_exact_reader(cls) else io.BytesIO(data)
    buf.seek(8)
    try:
        msg = cls._decode_one(buf)
    except DecodeError:
        raise
    except (struct.error, ValueError, UnicodeDecodeError, IndexError, MemoryError, OverflowError) as exc:
        raise DecodeError(Reject.TRUNCATED, f"{cls.__name__}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - generated decoders raise assorted errors
        raise DecodeError(Reject.MALFORMED, f"{cls.__name__}: {type(exc).__name__}: {exc}") from None
    if buf.tell() != len(data):
        raise DecodeError(Reject.TRAILING, f"{len(data) - buf.tell()} bytes after {cls.__name__}")
    if sealed(cls) and not checksum_ok(data):
        raise DecodeError(Reject.CHECKSUM, f"{cls.__name__}: crc does not match its bytes")
    # check_finite=False skips only the finiteness test: sizes are still checked in full
    if not _fast_check(msg, cls, check_finite):
        _walk_check(msg, cls, check_finite)
    if check_finite:
        bad = plausibility.violation(msg)
        if bad is not None:
            raise DecodeError(Reject.OUT_OF_RANGE, bad)
    return msg


def is_finite(msg: object) -> bool:
    """True when every float field of ``msg`` (recursively) is finite (and within
    MAX_ABS_VALUE, as :func:`decode` asks of it)."""
    if _fast_check(msg, type(msg)):
        return True
    try:
        _walk_check(msg, type(msg))
    except DecodeError:
        return False
    return True
