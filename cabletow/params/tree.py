"""A parameter tree by dotted path: list, read, replace, and to and from plain dicts.

Every parameter of a process has one dotted path from its root group
(``observer.epsilon``, ``mpc.horizon_n``); the command line, the log, live tuning and the
reference all name it so.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def leaves(group: Any, prefix: str = "") -> list[tuple[str, dataclasses.Field, Any]]:
    """(dotted path, field, value) of every leaf parameter of ``group``, in field order."""
    out = []
    for f in dataclasses.fields(group):
        value = getattr(group, f.name)
        if dataclasses.is_dataclass(value):
            out += leaves(value, f"{prefix}{f.name}.")
        else:
            out.append((f"{prefix}{f.name}", f, value))
    return out


def paths(group: Any) -> list[str]:
    """Every leaf parameter of ``group`` as a dotted path, in field order."""
    return [path for path, _, _ in leaves(group)]


def field_of(group: Any, dotted: str) -> dataclasses.Field:
    """The declaration of leaf ``dotted`` (KeyError if there is none)."""
    *head, last = dotted.split(".")
    for part in head:
        group = _child(group, part, dotted)
    fields = {f.name: f for f in dataclasses.fields(group)} if dataclasses.is_dataclass(group) else {}
    if last not in fields:
        raise KeyError(dotted)
    return fields[last]


def get(group: Any, dotted: str) -> Any:
    """The value of parameter ``dotted`` (KeyError if there is none)."""
    for part in dotted.split("."):
        group = _child(group, part, dotted)
    return group


def _child(group: Any, name: str, dotted: str) -> Any:
    if not dataclasses.is_dataclass(group) or name not in {f.name for f in dataclasses.fields(group)}:
        raise KeyError(dotted)
    return getattr(group, name)


def replace(group: Any, dotted: str, value: Any) -> Any:
    """``group`` with parameter ``dotted`` set to ``value`` (numbers converted to the field's
    kind); the groups on the way are rebuilt, so their checks run again."""
    head, _, rest = dotted.partition(".")
    current = _child(group, head, dotted)
    if rest:
        return dataclasses.replace(group, **{head: replace(current, rest, value)})
    if isinstance(current, bool):
        value = bool(value)
    elif isinstance(current, (int, float)) and not isinstance(value, bool):
        value = type(current)(value)
    return dataclasses.replace(group, **{head: value})


def to_dict(group: Any) -> dict[str, Any]:
    """Plain nested dict of ``group`` (what the log records and :func:`from_dict` rebuilds)."""
    return dataclasses.asdict(group) if dataclasses.is_dataclass(group) else {}


def from_dict(cls: type, values: dict[str, Any]) -> Any:
    """The group ``cls`` from :func:`to_dict` output (missing keys: defaults; lists: tuples);
    KeyError naming an unknown key."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in fields:
            raise KeyError(f"{cls.__name__} has no parameter {key!r}")
        sub = _default(fields[key])
        if isinstance(value, dict) and dataclasses.is_dataclass(sub):
            kwargs[key] = from_dict(type(sub), value)
        elif isinstance(value, list):
            kwargs[key] = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def tunable(group: Any) -> tuple[str, ...]:
    """Dotted paths of the parameters declared ``tunable``."""
    return tuple(path for path, f, _ in leaves(group) if f.metadata.get("tunable"))
