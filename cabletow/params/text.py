"""Parameters from text: ``KEY=VALUE`` pairs of a command line, each value read by its
parameter's kind, applied to a group with errors a user can act on."""

from __future__ import annotations

import difflib
from typing import Any

from cabletow.params import tree
from cabletow.params.declare import violation

TRUE_WORDS = ("1", "true", "yes", "on")
FALSE_WORDS = ("0", "false", "no", "off")


class ParamError(ValueError):
    """A setting a group rejects: unknown key (``near``: the nearest valid ones), unparsable
    value, or a value its declaration refuses."""

    def __init__(self, message: str, key: str = "", near: tuple[str, ...] = ()):
        super().__init__(message)
        self.key, self.near = key, near


def parse_pairs(pairs: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``["a.b=1", ...]`` -> ``{"a.b": "1", ...}``; ParamError for an item without ``=``."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ParamError(f"--set expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value.strip()
    return out


def parse_bool(text: str) -> bool:
    word = text.strip().lower()
    if word in TRUE_WORDS:
        return True
    if word in FALSE_WORDS:
        return False
    raise ValueError(f"not a boolean: {text!r} (true/false)")


def parse_value(current: Any, text: str, variable_length: bool = False) -> Any:
    """``text`` read as the kind of ``current``: bool, int, float, str, or a tuple of numbers
    written ``x,y,z`` (of the same length unless ``variable_length``)."""
    text = str(text).strip()
    if isinstance(current, bool):
        return parse_bool(text)
    if isinstance(current, int):
        return int(text)
    if isinstance(current, float):
        return float(text)
    if isinstance(current, tuple):
        parts = [p for p in text.replace("(", "").replace(")", "").split(",") if p.strip()]
        values = tuple(float(p) for p in parts)
        if not variable_length and len(values) != len(current):
            raise ValueError(f"expected {len(current)} comma-separated numbers")
        return values
    return text


def apply_sets(group: Any, sets: dict[str, str]) -> Any:
    """``group`` with each ``dotted=text`` of ``sets`` applied; ParamError if one is refused."""
    for key, text in sets.items():
        try:
            f = tree.field_of(group, key)
        except KeyError:
            raise unknown_key(key, tree.paths(group)) from None
        current = tree.get(group, key)
        try:
            value = parse_value(current, text, f.metadata.get("variable_length", False))
        except ValueError as exc:
            raise ParamError(f"{key} = {text}: bad value, {_reason(current, exc)}") from None
        problem = violation(f, value)
        if problem:
            raise ParamError(f"{key} = {text} is {problem}")
        try:
            group = tree.replace(group, key, value)
        except (TypeError, ValueError) as exc:  # a relation between fields (__post_init__)
            raise ParamError(f"{key} = {text}: {exc}") from None
    return group


def _reason(current: Any, exc: ValueError) -> str:
    if isinstance(current, float):
        return "not a number"
    if isinstance(current, int) and not isinstance(current, bool):
        return "not a whole number"
    return str(exc)


def unknown_key(key: str, valid: list[str]) -> ParamError:
    """The error for a key that names no parameter, with the nearest valid ones."""
    near = difflib.get_close_matches(key, valid, n=3, cutoff=0.5) or \
        [p for p in valid if p.rsplit(".", 1)[-1] == key.rsplit(".", 1)[-1]][:3]
    hint = f"; did you mean {', '.join(near)}?" if near else f"; valid: {', '.join(valid)}"
    return ParamError(f"unknown parameter {key!r}{hint}", key, tuple(near))
