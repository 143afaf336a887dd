"""Declaring a parameter: once, beside the code that uses it, with its unit and bounds.

A parameter group is a frozen dataclass decorated with :func:`parameters`; each leaf is a
field declared with :func:`param`, its one-line doc the string literal right below it::

    @parameters
    class HighGainParams:
        epsilon: float = param(0.05, "s", (1e-3, 1.0), tunable=True)
        \"\"\"High-gain time scale eps of (6)/(7): error poles at about -1/eps.\"\"\"

A group nests the groups of the algorithms it configures (a node's parameters hold its
algorithm's, they do not copy them). Constructing a group checks every leaf against its
declaration (:func:`check`), so an out-of-range value is refused wherever it comes from: the
command line, a log, a live PARAM_REQUEST or code.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

UNITLESS = "-"
"""The unit of a ratio, a count, a flag or a name."""
UNBOUNDED = (-math.inf, math.inf)


def param(default: Any, unit: str, bounds: tuple[float, float] | None = None, *,
          choices: tuple[str, ...] | None = None, tunable: bool = False,
          variable_length: bool = False) -> Any:
    """A parameter field: ``default``, ``unit`` (SI, e.g. "m/s", or "-"), ``bounds`` (lo, hi)
    for a number or each number of a tuple (None for a bool or a name), ``choices`` for a
    name, ``tunable`` if it may change live (PARAM_REQUEST), ``variable_length`` for a tuple
    whose length may change."""
    meta = {"unit": unit, "tunable": tunable, "variable_length": variable_length}
    if bounds is not None:
        lo, hi = bounds
        if not lo <= hi:
            raise ValueError(f"param bounds ({lo}, {hi}) are empty")
        meta["bounds"] = (float(lo), float(hi))
    if choices is not None:
        meta["choices"] = tuple(choices)
    return dataclasses.field(default=default, metadata=meta)


def parameters(cls: type) -> type:
    """Make ``cls`` a frozen parameter group that checks its leaves when constructed (before
    the class's own ``__post_init__``, which checks relations between fields)."""
    own = cls.__dict__.get("__post_init__")

    def __post_init__(self) -> None:
        check(self)
        if own is not None:
            own(self)

    cls.__post_init__ = __post_init__
    cls.__parameters__ = True
    return dataclasses.dataclass(frozen=True)(cls)


def is_group(obj: Any) -> bool:
    """True for an instance or class made by :func:`parameters`."""
    return getattr(obj, "__parameters__", False) is True and dataclasses.is_dataclass(obj)


def check(group: Any) -> None:
    """ValueError naming the first leaf of ``group`` (not its nested groups, which checked
    themselves) outside its declaration."""
    for f in dataclasses.fields(group):
        value = getattr(group, f.name)
        if dataclasses.is_dataclass(value):
            continue
        problem = violation(f, value)
        if problem:
            raise ValueError(f"{type(group).__name__}.{f.name} = {value!r}: {problem}")


def violation(f: dataclasses.Field, value: Any) -> str:
    """What is wrong with ``value`` for the declared field ``f`` ("" if nothing)."""
    choices = f.metadata.get("choices")
    if choices is not None:
        return "" if value in choices else f"not one of {', '.join(map(str, choices))}"
    lo, hi = f.metadata.get("bounds", UNBOUNDED)
    numbers = value if isinstance(value, tuple) else (value,)
    for x in numbers:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            continue
        if not lo <= x <= hi:  # NaN fails too
            return f"out of range: it must lie in [{lo:g}, {hi:g}]"
    return ""
