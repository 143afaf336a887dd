"""A toy two-node pipeline (signal source -> first-order filter) for runtime and replay tests.

Not part of the robot stack: it exercises the node contract, composition, the launcher and
replay on something small enough to reason about exactly. Registered as test fixtures
(``toy_source``, ``toy_filter``) when imported; the test suite names this module in
``$CABLETOW_EXTRA_NODES`` (tests/conftest.py), so every process the tests start knows them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cabletow import channels, msgs, nodes
from cabletow.runtime.node import Inbox, Input, Node, Outputs

SIGNAL = "TOY_SIGNAL"
FILTERED = "TOY_FILTERED"
channels.register(SIGNAL, msgs.odometry_pose_t)
channels.register(FILTERED, msgs.odometry_pose_t)


@dataclass(frozen=True)
class SourceParams:
    frequency_hz: float = 1.0
    """Frequency of the sine on p[0] [Hz]."""
    period_s: float = 0.01
    """Step period [s]."""


class ToySource(Node):
    name = "toy_source"
    outputs = (SIGNAL,)

    def __init__(self, params: SourceParams = SourceParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s

    def step(self, t: float, inbox: Inbox) -> Outputs:
        m = msgs.odometry_pose_t()
        m.p = [math.sin(2 * math.pi * self.params.frequency_hz * t), t, 0.0]
        m.quat = [1.0, 0.0, 0.0, 0.0]
        return {SIGNAL: m}

    def safe_output(self, t: float, reason: str) -> Outputs:
        return {}


@dataclass(frozen=True)
class FilterParams:
    alpha: float = field(default=0.2, metadata={"bounds": (0.0, 1.0)})
    """Smoothing factor of y += alpha (u - y) per step [-]."""
    period_s: float = 0.01
    max_age_s: float = 0.05
    """Older input is stale: hold the output [s]."""


class ToyFilter(Node):
    name = "toy_filter"
    outputs = (FILTERED,)
    tunable = ("alpha",)

    def __init__(self, params: FilterParams = FilterParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (Input(SIGNAL, params.max_age_s, period_s=params.period_s),)
        self.y = 0.0

    def step(self, t: float, inbox: Inbox) -> Outputs:
        u = inbox.get(SIGNAL)
        self.fallback = "" if u is not None else "hold"
        if u is not None:
            if u.p[2] > 1e3:
                raise ValueError("toy input out of range")
            self.y += self.params.alpha * (u.p[0] - self.y)
        m = msgs.odometry_pose_t()
        m.p = [self.y, 0.0, 0.0]
        m.quat = [1.0, 0.0, 0.0, 0.0]
        return {FILTERED: m}

    def safe_output(self, t: float, reason: str) -> Outputs:
        m = msgs.odometry_pose_t()
        m.p = [self.y, 0.0, 0.0]
        m.quat = [1.0, 0.0, 0.0, 0.0]
        return {FILTERED: m}


# one node per robot, so ``--split`` has traffic to carry
nodes.register("toy_source", nodes.NodeEntry(__name__, "ToySource", "SourceParams", fixture=True, side="quadruped"))
nodes.register("toy_filter", nodes.NodeEntry(__name__, "ToyFilter", "FilterParams", fixture=True, side="quadrotor"))
