"""LCM messages as JSON: a decoded message as JSON-ready values, and its type as a JSON Schema
whose field descriptions are the ``.lcm`` comments (what, frame, unit). Used by the JSON export
(what Foxglove opens) and by ``log diff`` to show a differing field."""

from __future__ import annotations

import math
import re

from cabletow.runtime import wire

_INT_TYPES = {"int8_t", "int16_t", "int32_t", "int64_t", "byte"}
_FIELD_LINE = re.compile(r"^\s*[\w.]+\s+(\w+)\s*(?:\[[^\]]*\]\s*)*;\s*(?://\s*(.*))?$")
_COMMENT_LINE = re.compile(r"^\s*//\s*(.*)$")


def plain(v: object) -> object:
    """A decoded LCM value as JSON-ready Python (lists, numbers, None for non-finite)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bool, int, str)) or v is None:
        return v
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "__slots__"):
        return to_dict(v)
    return v


def to_dict(msg: object) -> dict:
    """A decoded LCM message as a dict of JSON-ready values."""
    return {name: plain(getattr(msg, name)) for name in type(msg).__slots__}


def field_descriptions(source: str) -> dict[str, str]:
    """Field name -> its comment in an ``.lcm`` source (what, frame, unit: the contract), a
    comment continued on the lines below included."""
    out: dict[str, str] = {}
    last = None
    for line in source.splitlines():
        m = _FIELD_LINE.match(line)
        if m:
            last = m.group(1)
            out[last] = (m.group(2) or "").strip()
            continue
        c = _COMMENT_LINE.match(line)
        if c and last is not None and line.startswith(" " * 8):  # an indented continuation
            out[last] = f"{out[last]} {c.group(1).strip()}".strip()
        else:
            last = None
    return out


def json_schema(cls: type) -> dict:
    """JSON Schema of an LCM message class, from its __slots__/__typenames__/__dimensions__."""
    s = _object_schema(cls)
    s["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    s["title"] = wire.message_type(cls).name
    if cls.__doc__:
        s["description"] = " ".join(cls.__doc__.split())
    return s


def _element_schema(tname: str) -> dict:
    if tname in _INT_TYPES:
        return {"type": "integer"}
    if tname in ("double", "float"):
        return {"type": ["number", "null"]}  # null: NaN/inf, which JSON cannot carry
    if tname == "boolean":
        return {"type": "boolean"}
    if tname == "string":
        return {"type": "string"}
    mt = wire.registry().get(tname) or wire.registry().get(f"cabletow.msgs.{tname}")
    if mt is None:
        return {}
    return _object_schema(mt.cls)


def _object_schema(cls: type) -> dict:
    props = {}
    notes = field_descriptions(wire.message_type(cls).source)
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        s = _element_schema(tname)
        for dim in reversed(dims or []):
            s = {"type": "array", "items": s}
            if isinstance(dim, int):
                s["minItems"] = s["maxItems"] = dim
        if notes.get(name):
            s = {**s, "description": notes[name]}
        props[name] = s
    return {"type": "object", "properties": props, "required": list(cls.__slots__),
            "additionalProperties": False}
