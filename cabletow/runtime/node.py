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
from dataclasses import dataclass
from typing import Any, Mapping

from cabletow import params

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
    params: Any = None
    """The node's parameter group (:mod:`cabletow.params`)."""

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
    @property
    def tunable(self) -> tuple[str, ...]:
        """Dotted paths of the parameters declared tunable (PARAM_REQUEST may change them)."""
        return params.tunable(self.params) if self.params is not None else ()

    def get_param(self, name: str) -> float:
        if name not in self.tunable:
            raise KeyError(f"{name!r} is not tunable on {self.name}; tunable: {', '.join(self.tunable)}")
        return float(params.get(self.params, name))

    def set_param(self, name: str, value: float) -> None:
        """Replace one tunable parameter (checked against its declaration)."""
        self.get_param(name)
        self.params = params.replace(self.params, name, value)
        self.on_params_changed()

    def param_bounds(self, name: str) -> tuple[float, float]:
        lo, hi = params.field_of(self.params, name).metadata.get("bounds", (float("-inf"), float("inf")))
        return float(lo), float(hi)

    def on_params_changed(self) -> None:
        """Rebuild whatever depends on ``params`` (default: nothing)."""


def to_utime(t: float) -> int:
    """Seconds -> integer microseconds (rounded: ticks are exact in µs)."""
    return int(round(t * US))


def from_utime(utime: int) -> float:
    return utime / US

