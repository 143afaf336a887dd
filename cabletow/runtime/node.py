"""The node contract: a pure core that turns received messages and time into messages to send.

A node reads no clock, socket or file. The runner (:mod:`cabletow.runtime.runner`) owns LCM,
scheduling, the clock, status and the treatment of bad input, and calls :meth:`Node.step` with
an :class:`Inbox` holding, for each declared input, the newest valid message whose ``utime`` is
not later than the step's time (``None`` when missing or stale). The same node runs as a
process, composed with others over ``memq://`` (:mod:`cabletow.runtime.compose`), and on
inputs read back from an MCAP log (:mod:`cabletow.replay`).
"""

from __future__ import annotations

import abc
import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

US = 1_000_000


@dataclass(frozen=True)
class Input:
    """One subscribed channel of a node.

    channel: LCM channel name (see ``cabletow/channels.py``).
    max_age_s: older than this (step time minus message utime) the input counts as stale and
        the node sees ``None`` [s].
    period_s: the producer's period [s]; in lockstep the runner waits for the producer's tick
        at or before the step time. ``None`` for event inputs (never waited for).
    lag: use the producer's tick strictly *before* the step time (breaks cycles such as the
        two MPCs exchanging trajectories). An event input published by another control process
        needs it to be deterministic in lockstep: a message stamped with the step's own tick
        may or may not have arrived when the step runs.
    delay_s: use (and in lockstep wait for) the producer's tick at or before the step time minus
        this [s]: for an input that is not worth waiting on its producer's current tick for,
        but must still be the same in every lockstep run.
    history: the node sees every message since its previous step (``inbox.all(channel)``)
        instead of only the newest.
    """

    channel: str
    max_age_s: float
    period_s: float | None = None
    lag: bool = False
    delay_s: float = 0.0
    history: bool = False

    @property
    def before_step(self) -> bool:
        """Whether the step uses only messages from before its own time (lag or delay)."""
        return self.lag or self.delay_s > 0.0


class Inbox:
    """What a node sees at one step: newest valid message per input (or None)."""

    def __init__(self, latest: Mapping[str, Any], ages: Mapping[str, float],
                 every: Mapping[str, list] | None = None):
        self._latest = dict(latest)
        self._ages = dict(ages)
        self._every = dict(every or {})

    def get(self, channel: str) -> Any | None:
        return self._latest.get(channel)

    __getitem__ = get

    def age(self, channel: str) -> float:
        """Seconds since the newest message on ``channel`` (inf if none ever arrived)."""
        return self._ages.get(channel, float("inf"))

    def all(self, channel: str) -> list:
        """Messages on a ``history`` input since the previous step, oldest first."""
        return list(self._every.get(channel, []))

    def channels(self) -> list[str]:
        return list(self._latest)


Outputs = dict[str, Any]
"""Channel -> LCM message (or list of messages) to publish. The runner sets ``seq``."""


class Node(abc.ABC):
    """Base class of every node.

    Subclasses set ``name``, ``period_s``, ``inputs``, ``outputs`` and a frozen-dataclass
    ``params``; implement :meth:`step` and :meth:`safe_output`.
    """

    name: str = "node"
    period_s: float = 0.01
    inputs: tuple[Input, ...] = ()
    outputs: tuple[str, ...] = ()
    passthrough: tuple[str, ...] = ()
    """Output channels carrying messages relayed from elsewhere (the robot link): published with
    their own ``seq``, so their consumers still see the producer's gaps."""
    tunable: tuple[str, ...] = ()
    """Dotted names of ``params`` fields that may be changed live (PARAM_REQUEST)."""

    params: Any = None

    def __init__(self) -> None:
        self.fallback = ""
        """Name of the safe behaviour used at the last step ("" = nominal)."""

    # -- the core ------------------------------------------------------------------------------
    @abc.abstractmethod
    def step(self, t: float, inbox: Inbox) -> Outputs:
        """Compute this step's messages from the inbox at time ``t`` [s]."""

    @abc.abstractmethod
    def safe_output(self, t: float, reason: str) -> Outputs:
        """The declared safe behaviour, used when :meth:`step` raised or produced garbage."""

    def status_values(self) -> dict[str, float]:
        """Node-specific figures for node_status_t (keys carry their unit)."""
        return {}

    # -- live tuning -----------------------------------------------------------------------------
    def get_param(self, name: str) -> float:
        if name not in self.tunable:
            raise KeyError(f"{name!r} is not tunable on {self.name}; tunable: {', '.join(self.tunable)}")
        obj = self.params
        for part in name.split("."):
            obj = getattr(obj, part)
        return float(obj)

    def set_param(self, name: str, value: float) -> None:
        """Replace one tunable field of the frozen params (validated by ``__post_init__``)."""
        self.get_param(name)
        self.params = replace_dotted(self.params, name, value)
        self.on_params_changed()

    def param_bounds(self, name: str) -> tuple[float, float]:
        field = _field_of(self.params, name)
        lo, hi = field.metadata.get("bounds", (float("-inf"), float("inf")))
        return float(lo), float(hi)

    def on_params_changed(self) -> None:
        """Rebuild whatever depends on ``params`` (default: nothing)."""


def param_paths(params: Any, prefix: str = "") -> list[str]:
    """Every leaf parameter of a (nested) params dataclass as a dotted path, in field order."""
    out = []
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            out += param_paths(value, f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


def check_bounds(params: Any, dotted: str) -> None:
    """ValueError if parameter ``dotted`` of ``params`` lies outside its declared ``bounds``."""
    field = _field_of(params, dotted)
    obj = params
    for part in dotted.split("."):
        obj = getattr(obj, part)
    lo, hi = field.metadata.get("bounds", (float("-inf"), float("inf")))
    if isinstance(obj, (int, float)) and not isinstance(obj, bool) and not lo <= obj <= hi:
        raise ValueError(f"{dotted} = {obj:g} is out of range: it must lie in [{lo:g}, {hi:g}]")


def _field_of(obj: Any, dotted: str) -> dataclasses.Field:
    *head, last = dotted.split(".")
    for part in head:
        obj = getattr(obj, part)
    return {f.name: f for f in dataclasses.fields(obj)}[last]


def replace_dotted(obj: Any, dotted: str, value: Any) -> Any:
    """``dataclasses.replace`` through nested frozen dataclasses: ``replace_dotted(p, "a.b", 1)``."""
    head, _, rest = dotted.partition(".")
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise KeyError(f"no parameter {dotted!r} in {type(obj).__name__}")
    if rest:
        return dataclasses.replace(obj, **{head: replace_dotted(getattr(obj, head), rest, value)})
    current = getattr(obj, head)
    if isinstance(current, bool):
        value = bool(value)
    elif isinstance(current, (int, float)):
        value = type(current)(value)
    return dataclasses.replace(obj, **{head: value})


def to_utime(t: float) -> int:
    """Seconds -> integer microseconds (rounded: ticks are exact in µs)."""
    return int(round(t * US))


def from_utime(utime: int) -> float:
    return utime / US
